"""The GP filter against impulses at a known rate (the controlled study).

    python studies/filter_impulses.py [--rates 0 0.015 0.03 0.1 0.3]
        [--run-lengths 1 5] [--steps 4000] [--action-scales 1.0 0.3] [--seed 0]
        [--out docs/results/impulse_study/filter]

The learner's training env of ``--detection exact --impulse-rate R
--impulse-run-length L`` (``build_env``: the true projection, corrupted by
``ImpulseNoise``, eqs. 7-8, Delta Det) is driven by uniformly random moves of up to
``scale x max_step_rad`` per joint (1.0: early exploration; smaller: the short moves
of a policy that fixates) for ``--steps`` steps. The learner's filter
(``make_gp_filter``: per-camera input, robust fit, th = 10 px, N_gp = 1000) then
judges the same stream twice: with the paper's one-transition test, and with the
two-step test (``--filter-two-step``). A transition is *corrupted* when its reward
read an impulse (the flag ``ImpulseNoise`` writes at t+1); the filter is scored on
the transitions after its fit:

- precision: the share of dropped transitions that were corrupted;
- recall: the share of corrupted transitions that were dropped;
- removal: the share of transitions dropped.

Writes ``filter_impulses.json`` and ``filter_impulses.png`` into ``--out``. Target:
recall >= 0.8 at precision >= 0.5 on isolated impulses.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Annotated

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDictBase  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from fixrl import keys  # noqa: E402
from fixrl.cli import parse  # noqa: E402
from fixrl.config.learner import LearnerConfig  # noqa: E402
from fixrl.options import (  # noqa: E402
    NON_EMPTY,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Range,
)
from fixrl.training.reward_env import build_env, make_gp_filter  # noqa: E402

RULES = {"paper": False, "two_step": True}  # the filter's test -> filter_two_step


def stream(cfg: LearnerConfig, steps: int, scale: float, seed: int) -> TensorDictBase:
    """``steps`` transitions of random moves in the learner's training env."""
    env = build_env(cfg, object_set="train", seed=seed, training=True)
    env.set_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    bound = scale * cfg.max_step_rad

    def policy(td: TensorDictBase) -> TensorDictBase:
        move = (torch.rand(3, generator=gen) * 2 - 1) * bound
        return td.set(keys.ACTION, move.to(torch.float32))

    with torch.no_grad():
        td = env.rollout(steps, policy, break_when_any_done=False)
    env.close()
    return td


def score(cfg: LearnerConfig, td: TensorDictBase) -> dict:
    """The learner's filter on the stream, scored after its fit by its own counters
    against the known impulses (``n_impulses``, ``n_caught``, ``precision_recall``)."""
    gp_filter = make_gp_filter(cfg, auto_fit=True)
    gp_filter(td.clone())
    judged = int(gp_filter.n_seen) - cfg.n_gp
    precision, recall = gp_filter.precision_recall()
    dropped = int(gp_filter.n_flagged)
    return {
        "judged": judged,
        "corrupted": int(gp_filter.n_impulses),
        "dropped": dropped,
        "caught": int(gp_filter.n_caught),
        "precision": None if math.isnan(precision) else precision,  # None: undefined
        "recall": None if math.isnan(recall) else recall,
        "removal": dropped / judged,
    }


def figure(rows: list[dict], path: Path) -> None:
    scales = sorted({r["action_scale"] for r in rows}, reverse=True)
    lengths = sorted({r["run_length"] for r in rows})
    fig, axes = plt.subplots(
        len(lengths), 2, figsize=(10, 3.6 * len(lengths)), squeeze=False
    )
    for i, length in enumerate(lengths):
        for j, metric in enumerate(("precision", "recall")):
            ax = axes[i, j]
            for rule, colour in (("paper", "tab:blue"), ("two_step", "tab:green")):
                for scale, style in zip(scales, ("-", "--", ":", "-."), strict=False):
                    pts = sorted(
                        (r["rate"], r[rule][metric])
                        for r in rows
                        if r["run_length"] == length
                        and r["action_scale"] == scale
                        and r[rule][metric] is not None
                        and r["rate"] > 0
                    )
                    if pts:
                        ax.plot(
                            *zip(*pts, strict=True),
                            style,
                            marker="o",
                            color=colour,
                            label=f"{rule} test, moves x{scale:g}",
                        )
            target = 0.5 if metric == "precision" else 0.8
            ax.axhline(target, color="gray", lw=0.8, ls=":")
            kind = "isolated" if length == 1 else f"runs of {length} steps"
            rates = sorted({r["rate"] for r in rows if r["rate"] > 0})
            ax.set(
                xscale="log",
                xticks=rates,
                xticklabels=[f"{r * 100:g} %" for r in rates],
                ylim=(0, 1.02),
                xlabel="impulse rate per camera",
                ylabel=metric,
                title=f"{metric}, {kind} impulses",
            )
            ax.minorticks_off()
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


Rate = Annotated[float, Range(0, 1, high_open=True)]


@dataclasses.dataclass(frozen=True)
class Options:
    """The command line of ``studies/filter_impulses.py``."""

    rates: Annotated[tuple[Rate, ...], NON_EMPTY] = (0.0, 0.015, 0.03, 0.1, 0.3)
    """Impulse rates of the streams, in [0, 1)."""
    run_lengths: Annotated[tuple[PositiveInt, ...], NON_EMPTY] = (1, 5)
    """Steps an impulse holds its wrong position."""
    action_scales: Annotated[tuple[PositiveFloat, ...], NON_EMPTY] = (1.0, 0.3)
    """Largest random move per joint, in units of max_step_rad."""
    steps: Annotated[int, Range(LearnerConfig.n_gp + 1)] = 4000
    """Steps of each stream; more than N_gp (the fit)."""
    seed: NonNegativeInt = 0
    """Seed of the env and of the moves."""
    out: str = "docs/results/impulse_study/filter"
    """Folder of filter_impulses.json and .png."""
    replot: bool = False
    """Only redraw the figure from <out>/filter_impulses.json."""


def main() -> None:
    a = parse(Options, description=__doc__.split("\n")[0])
    if a.replot:
        report = json.loads((Path(a.out) / "filter_impulses.json").read_text())
        figure(report["rows"], Path(a.out) / "filter_impulses.png")
        return
    base = LearnerConfig(reward="filtered", detection="exact", seed=a.seed)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    combos = [
        (rate, length, scale)
        for length in a.run_lengths
        for rate in a.rates
        if not (rate == 0 and length > 1)  # rate 0 has no runs
        for scale in a.action_scales
    ]
    rows, start = [], time.time()
    for rate, length, scale in tqdm(combos, desc="streams"):
        cfg = dataclasses.replace(
            base,
            impulse_rate=rate,
            impulse_run_length=length,
            filter_two_step=True,  # the env writes the two-step keys; rules below
        )
        td = stream(cfg, a.steps, scale, a.seed)
        row = {"rate": rate, "run_length": length, "action_scale": scale}
        for rule, two_step in RULES.items():
            row[rule] = score(dataclasses.replace(cfg, filter_two_step=two_step), td)
        rows.append(row)
        tqdm.write(json.dumps(row))
    report = {
        "command": "python studies/filter_impulses.py "
        + " ".join(
            f"--{k.replace('_', '-')} "
            + (" ".join(map(str, v)) if isinstance(v, tuple) else str(v))
            for k, v in dataclasses.asdict(a).items()
            if not isinstance(v, bool)  # --replot: not part of a measuring run
        ),
        "steps_per_stream": a.steps,
        "n_gp": base.n_gp,
        "threshold_px": base.filter_threshold_px,
        "per_camera_input": base.filter_per_camera,
        "likelihood": base.gp_likelihood,
        "seconds": round(time.time() - start, 1),
        "targets": {"precision": 0.5, "recall": 0.8, "on": "isolated impulses"},
        "rows": rows,
    }
    (out / "filter_impulses.json").write_text(json.dumps(report, indent=2) + "\n")
    figure(rows, out / "filter_impulses.png")
    print(f"wrote {out}/filter_impulses.json and .png")


if __name__ == "__main__":
    main()
