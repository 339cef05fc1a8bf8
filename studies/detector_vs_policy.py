"""Does the weak-reward policy's error follow its detector's error, object by object?

    python studies/detector_vs_policy.py \
        --runs docs/results/table2/filtered_s0 [more run folders] \
        [--study docs/results/detection/study.json] [--variant rgb-blob-floor] \
        [--states near] [--out docs/results/table2/detector_vs_policy]

Per object: the policy's mean final e_p (Algorithm 2's ``per_object.json`` of each
run, in the run folder or its ``evaluation/``, averaged over the runs) against the
detector's median error on that object (``studies/detection_study.py``'s
``study.json``: variant ``--variant``, camera-states ``--states``: ``near`` = object
near the image centre, where a fixating policy ends; ``explore`` = random
exploration). Spearman's rank correlation over the training objects, the test objects
and all. Writes ``detector_vs_policy.json`` and ``.png`` into ``--out``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fixrl.cli import parse, usage_error  # noqa: E402
from fixrl.experiments.detection_stats import spearman  # noqa: E402
from fixrl.options import NON_EMPTY  # noqa: E402

SETS = ("train", "test")


def per_object(run: Path) -> dict:
    for path in (run / "per_object.json", run / "evaluation" / "per_object.json"):
        if path.exists():
            return json.loads(path.read_text())
    raise SystemExit(f"no per_object.json in {run} or {run}/evaluation")


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/detector_vs_policy.py``."""

    runs: Annotated[tuple[str, ...], NON_EMPTY]
    """Run folders of the policy (their per_object.json, or evaluation/'s)."""
    study: str = "docs/results/detection/study.json"
    """The detection study's study.json (studies/detection_study.py)."""
    variant: str = "rgb-blob-floor"
    """The detector variant of the study."""
    states: Literal["near", "explore"] = "near"
    """Camera-states of the detector's error: 'near' fixation or 'explore'."""
    out: str = "runs/detector_vs_policy"
    """Folder of detector_vs_policy.json and .png."""


def main() -> None:
    a = parse(Options, description=__doc__.split("\n")[0])
    study = json.loads(Path(a.study).read_text())
    if a.variant not in study["variants"]:
        usage_error(
            Options,
            f"--variant {a.variant!r} is not in {a.study}: {list(study['variants'])}",
        )
    detector = study["variants"][a.variant][a.states]["per_object"]
    tables = [per_object(Path(r)) for r in a.runs]
    rows = []
    for object_set in SETS:
        names = sorted(set.intersection(*(set(t[object_set]) for t in tables)))
        for name in names:
            if name not in detector:
                continue
            rows.append(
                {
                    "object": name,
                    "set": object_set,
                    "detector_median_px": detector[name]["median_px"],
                    "policy_mean_px": float(
                        np.mean([t[object_set][name]["mean"] for t in tables])
                    ),
                }
            )
    if len(rows) < 3:
        raise SystemExit(f"only {len(rows)} objects in common: nothing to correlate")

    def rho(subset: list[dict]) -> float | None:
        if len(subset) < 3:
            return None
        return spearman(
            [r["detector_median_px"] for r in subset],
            [r["policy_mean_px"] for r in subset],
        )

    report = {
        "runs": a.runs,
        "study": a.study,
        "variant": a.variant,
        "states": a.states,
        "spearman": {
            **{s: rho([r for r in rows if r["set"] == s]) for s in SETS},
            "all": rho(rows),
        },
        "n_objects": {s: sum(r["set"] == s for r in rows) for s in SETS},
        "objects": rows,
    }
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "detector_vs_policy.json").write_text(json.dumps(report, indent=2) + "\n")

    fig, ax = plt.subplots(figsize=(6.5, 5))
    for object_set, marker in (("train", "o"), ("test", "s")):
        mine = [r for r in rows if r["set"] == object_set]
        ax.scatter(
            [r["detector_median_px"] for r in mine],
            [r["policy_mean_px"] for r in mine],
            marker=marker,
            label=f"{object_set} (rho = {_fmt(report['spearman'][object_set])})",
        )
        for r in mine:
            ax.annotate(
                r["object"],
                (r["detector_median_px"], r["policy_mean_px"]),
                fontsize=6,
                xytext=(3, 2),
                textcoords="offset points",
            )
    ax.set(
        xscale="log",
        yscale="log",
        xlabel=f"detector median error, {a.variant}, {a.states} (px)",
        ylabel="policy mean e_p (px)",
        title=f"Per object: Spearman rho = {report['spearman']['all']:.2f} (all)",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "detector_vs_policy.png", dpi=110)
    print(json.dumps(report["spearman"]))


if __name__ == "__main__":
    main()
