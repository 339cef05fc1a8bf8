"""Table II rows and per-object errors of full runs side by side: the colour detector's
filtered runs against the gray detector's and the supervised reward.

    python studies/compare_detectors.py \
        --runs "colour (rgb, blob, floor)=runs/full_rgb_s0" \
               "gray (paper's detector)=docs/results/full_filtered" \
        --supervised docs/results/ablation_full/report.json \
        --out docs/results/full_rgb

A run is a run folder (its ``evaluation/table.json`` and ``evaluation/per_object.json``)
or a folder holding those two files directly (the copies under ``docs/results/``).
Several folders under one label (``label=a,b``) are averaged, seed by seed. The
supervised reference is the per-object table of an ablation report. Writes
``comparison.md``, ``comparison.json`` and ``per_object.png`` into ``--out``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fixrl.cli import parse
from fixrl.options import NON_EMPTY

SETS = ("train", "test")


def load_run(folder: Path) -> tuple[dict, dict]:
    """(Table II row {set: stats}, per object {set: {object: stats}}) of one run."""
    for base in (folder / "evaluation", folder):
        if (base / "table.json").is_file() and (base / "per_object.json").is_file():
            table = json.loads((base / "table.json").read_text())
            return table, json.loads((base / "per_object.json").read_text())
    raise FileNotFoundError(
        f"{folder} has no evaluation/table.json + per_object.json (nor the two files "
        "directly): evaluate the run first (recipes/ddpg_filtered.py --eval-only)"
    )


def combine(folders: list[Path]) -> dict:
    """Mean over seeds of the mean e_p, overall and per object, and the seed count."""
    runs = [load_run(f) for f in folders]
    out = {"seeds": len(runs), "folders": [str(f) for f in folders]}
    for s in SETS:
        means = [t[s]["mean"] for t, _ in runs]
        out[s] = {
            "mean": float(np.mean(means)),
            "per_seed_mean": means,
            "median": float(np.mean([t[s]["median"] for t, _ in runs])),
            "episodes": [t[s]["n"] for t, _ in runs],
            "per_object": {
                obj: float(np.mean([p[s][obj]["mean"] for _, p in runs]))
                for obj in runs[0][1][s]
            },
        }
    return out


def supervised_reference(path: Path) -> dict:
    report = json.loads(path.read_text())
    out = {}
    for s in SETS:
        out[s] = {
            "mean": report["table"][s]["supervised"]["mean"],
            "seeds": report["table"][s]["supervised"]["seeds"],
            "per_object": {
                o: v["supervised"] for o, v in report["per_object"][s].items()
            },
        }
    return out


def write(results: dict, supervised: dict | None, out: Path) -> None:
    labels = list(results)
    lines = ["| | " + " | ".join(labels) + (" | supervised |" if supervised else " |")]
    lines.append("|---" * (len(labels) + 1 + bool(supervised)) + "|")
    for s in SETS:
        row = [f"{results[k][s]['mean']:.2f}" for k in labels]
        ref = [f"{supervised[s]['mean']:.2f}"] if supervised else []
        lines.append(f"| **{s} mean e_p (px)** | " + " | ".join(row + ref) + " |")
        row = [
            f"{results[k]['seeds']} × {'/'.join(map(str, results[k][s]['episodes']))}"
            for k in labels
        ]
        ref = [f"{supervised[s]['seeds']} seed(s)"] if supervised else []
        lines.append(f"| {s}: seeds × episodes | " + " | ".join(row + ref) + " |")
        for obj in results[labels[0]][s]["per_object"]:
            row = [f"{results[k][s]['per_object'][obj]:.2f}" for k in labels]
            ref = (
                [f"{supervised[s]['per_object'].get(obj, float('nan')):.2f}"]
                if supervised
                else []
            )
            lines.append(f"| {s}: {obj} | " + " | ".join(row + ref) + " |")
    if supervised:
        lines += ["", "Mean e_p over the supervised reward's:", ""]
        for k in labels:
            ratios = [results[k][s]["mean"] / supervised[s]["mean"] for s in SETS]
            lines.append(f"- {k}: train {ratios[0]:.2f}, test {ratios[1]:.2f}")
    (out / "comparison.md").write_text("\n".join(lines) + "\n")
    payload = {"runs": results, "supervised": supervised}
    (out / "comparison.json").write_text(json.dumps(payload, indent=2) + "\n")

    fig, axes = plt.subplots(1, 2, figsize=(13, 4), sharey=True)
    for ax, s in zip(axes, SETS, strict=True):
        objects = list(results[labels[0]][s]["per_object"])
        series = {k: [results[k][s]["per_object"][o] for o in objects] for k in labels}
        if supervised:
            series["supervised"] = [
                supervised[s]["per_object"].get(o, np.nan) for o in objects
            ]
        width = 0.8 / len(series)
        x = np.arange(len(objects))
        for i, (k, v) in enumerate(series.items()):
            ax.bar(x + i * width, v, width, label=k)
        ax.axhline(5.0, color="k", ls="--", lw=0.8, label="5 px")
        ax.set_xticks(x + 0.4 - width / 2, objects, rotation=40, ha="right", fontsize=8)
        ax.set(title=f"{s} objects", ylabel="mean final e_p (px)", yscale="log")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "per_object.png", dpi=120)
    plt.close(fig)


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/compare_detectors.py``."""

    runs: Annotated[tuple[str, ...], NON_EMPTY]
    """The runs compared, each as label=folder[,folder]."""
    out: str
    """Folder of comparison.md, comparison.json and per_object.png."""
    supervised: str = ""
    """An ablation report.json, the supervised reference ('': none)."""


def main() -> None:
    a = parse(Options, description=__doc__)
    results = {}
    for spec in a.runs:
        if "=" not in spec:
            raise ValueError(f"--runs entries are label=folder[,folder], got {spec!r}")
        label, folders = spec.split("=", 1)
        results[label] = combine([Path(f) for f in folders.split(",")])
    supervised = supervised_reference(Path(a.supervised)) if a.supervised else None
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    write(results, supervised, out)
    print((out / "comparison.md").read_text())


if __name__ == "__main__":
    main()
