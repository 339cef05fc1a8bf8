"""The learner's levers side by side: learning speed from the greedy curve, final e_p
per object set, the generalisation gap and the training rate, against a baseline.

    python studies/levers_report.py --sweep-dir runs/levers \
        --out docs/results/levers/screen_s0

Every finished run folder ``<case>_s<seed>`` of the sweep (``recipes/ablation_noise.py
--preset levers``) is one lever (its case's options, ``fixrl.experiments.cases``) at
one seed. Per case, averaged over its seeds:

- the final e_p of Algorithm 2 on each evaluated set (train, test, eval) and its
  ratio to ``--baseline``'s;
- the evaluation-only set against the test set (``eval / test``; the target: at
  most 1.3) and its worst object;
- the greedy curve (logged every ``--greedy-eval-every`` steps during training on
  fixed placements of the training objects): its value at ``--at-step``, its last
  value, and the steps until it stays <= 5 px
  (``fixrl.evaluation.greedy_curve.steps_until_stays_below``);
- the training rate (the median of the logged ``steps_per_s``).

One seed per case is a screen, not a verdict: the report says how many seeds each
row has. Writes ``report.json``, ``report.md`` and ``levers.png`` (the greedy curves
and the final e_p per set).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fixrl.cli import parse
from fixrl.evaluation.greedy_curve import (
    STAY_BELOW_PX,
    read_greedy_curve,
    steps_until_stays_below,
)
from fixrl.experiments.cases import CASES
from fixrl.experiments.table2_stats import EVAL_VS_TEST, EXTRA_SETS, load_errors
from fixrl.experiments.table2_stats import SETS as PAPER_SETS
from fixrl.options import PositiveFloat, PositiveInt
from fixrl.training.learning_curve import read_scalar_csv
from fixrl.training.run_folder import RunFolder

SETS = PAPER_SETS + EXTRA_SETS  # train, test, eval


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/levers_report.py``."""

    sweep_dir: Path = Path("runs/levers")
    """Folder of the run folders <case>_s<seed>."""
    out: Path = Path("docs/results/levers/screen_s0")
    """Folder of report.json, report.md and levers.png."""
    baseline: str = "filtered"
    """The case the others are compared with (the default learner)."""
    at_step: PositiveInt = 10_000
    """The step at which the greedy e_p is read (the learning-speed target's)."""
    stay_below_px: PositiveFloat = STAY_BELOW_PX
    """The greedy curve's threshold: steps until it stays at or below it."""


def find_runs(sweep_dir: Path) -> dict[str, list[RunFolder]]:
    """{case: its finished run folders}, cases in the order of ``CASES``."""
    found: dict[str, list[RunFolder]] = {}
    for path in sorted(sweep_dir.glob("*_s*")):
        match = re.fullmatch(r"(.+)_s(\d+)", path.name)
        run = RunFolder(path)
        if match and match[1] in CASES and run.finished():
            found.setdefault(match[1], []).append(run)
    return {case: found[case] for case in CASES if case in found}


def mean_errors(run: RunFolder, object_set: str) -> float | None:
    """Algorithm 2's mean e_p of the run on the set (None: not evaluated on it)."""
    if not run.errors(object_set).exists():
        return None
    return float(load_errors(run.path, object_set).mean())


def worst_object(run: RunFolder, object_set: str) -> tuple[str, float] | None:
    table = json.loads(run.per_object.read_text()).get(object_set)
    if not table:
        return None
    name = max(table, key=lambda n: table[n]["mean"])
    return name, float(table[name]["mean"])


def greedy_at(steps: np.ndarray, values: np.ndarray, step: int) -> float | None:
    """The greedy e_p logged at ``step`` (or the last one before it)."""
    before = np.nonzero(steps <= step)[0]
    return float(values[before[-1]]) if before.size else None


def _mean(values: list) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def summarise_case(case: str, runs: list[RunFolder], args: Options) -> dict:
    """One case over its seeds: means of each seed's figures, and the seeds'."""
    seeds = []
    for run in runs:
        steps, values = read_greedy_curve(run.path)
        _, rates = read_scalar_csv(run.scalar("steps_per_s"))
        seeds.append(
            {
                "run": run.name,
                "final": {s: mean_errors(run, s) for s in SETS},
                "greedy_at_step": greedy_at(steps, values, args.at_step),
                "greedy_last": float(values[-1]) if values.size else None,
                "greedy_stays_below": steps_until_stays_below(
                    steps, values, args.stay_below_px
                )
                if values.size
                else None,
                "steps_per_s": float(np.median(rates)) if rates.size else None,
                "worst_eval_object": worst_object(run, "eval"),
            }
        )
    final = {s: _mean([seed["final"][s] for seed in seeds]) for s in SETS}
    stays = [seed["greedy_stays_below"] for seed in seeds]
    return {
        "options": list(CASES[case]),
        "seeds": len(seeds),
        "final": final,
        "eval_over_test": final["eval"] / final["test"]
        if final["eval"] is not None and final["test"]
        else None,
        "greedy_at_step": _mean([seed["greedy_at_step"] for seed in seeds]),
        "greedy_last": _mean([seed["greedy_last"] for seed in seeds]),
        # a seed that never stays below counts as not reached: the case's figure
        # is the slowest seed's
        "greedy_stays_below": None if None in stays else max(stays),
        "steps_per_s": _mean([seed["steps_per_s"] for seed in seeds]),
        "per_seed": seeds,
    }


def summarise(runs: dict[str, list[RunFolder]], args: Options) -> dict:
    cases = {
        case: summarise_case(case, folders, args) for case, folders in runs.items()
    }
    base = cases.get(args.baseline)
    for entry in cases.values():
        entry["vs_baseline"] = (
            {
                s: entry["final"][s] / base["final"][s]
                if entry["final"][s] is not None and base["final"][s]
                else None
                for s in SETS
            }
            if base is not None
            else None
        )
        entry["rate_vs_baseline"] = (
            entry["steps_per_s"] / base["steps_per_s"]
            if base is not None and entry["steps_per_s"] and base["steps_per_s"]
            else None
        )
    configs = [f.read_config() for folders in runs.values() for f in folders]
    return {
        "baseline": args.baseline,
        "budget": {
            "total_steps": sorted({c["total_steps"] for c in configs}),
            "eval_episodes": sorted({c["eval_episodes"] for c in configs}),
            "greedy_eval_every": sorted({c["greedy_eval_every"] for c in configs}),
            "greedy_eval_episodes": sorted(
                {c["greedy_eval_episodes"] for c in configs}
            ),
            "seeds": {case: entry["seeds"] for case, entry in cases.items()},
        },
        "at_step": args.at_step,
        "stay_below_px": args.stay_below_px,
        "eval_over_test_target": EVAL_VS_TEST,
        "cases": cases,
    }


def _fmt(value, spec: str = ".2f") -> str:
    return "n/a" if value is None else format(value, spec)


def markdown(report: dict) -> str:
    b = report["budget"]
    lines = [
        "# The learner's levers side by side",
        "",
        f"Budget: {b['total_steps']} training steps per run, {b['eval_episodes']} "
        f"evaluation episodes per set; the greedy curve every {b['greedy_eval_every']} "
        f"steps on {b['greedy_eval_episodes']} episodes; seeds per case: "
        + ", ".join(f"{c} {n}" for c, n in b["seeds"].items())
        + ". A screen: one seed cannot tell a lever from the spread between seeds.",
        "",
        f"| case | train | test | eval | eval / test | greedy @ {report['at_step']} "
        f"| greedy last | stays <= {report['stay_below_px']:g} px from | steps/s "
        "| train vs baseline | test vs baseline |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case, e in report["cases"].items():
        vs = e["vs_baseline"] or {}
        stays = e["greedy_stays_below"]
        lines.append(
            f"| {case} | {_fmt(e['final']['train'])} | {_fmt(e['final']['test'])} "
            f"| {_fmt(e['final']['eval'])} | {_fmt(e['eval_over_test'])} "
            f"| {_fmt(e['greedy_at_step'], '.1f')} | {_fmt(e['greedy_last'], '.1f')} "
            f"| {'not reached' if stays is None else stays} "
            f"| {_fmt(e['steps_per_s'], '.1f')} | {_fmt(vs.get('train'))} "
            f"| {_fmt(vs.get('test'))} |"
        )
    lines += ["", "Options of each case, beyond the default:", ""]
    for case, e in report["cases"].items():
        worst = [s["worst_eval_object"] for s in e["per_seed"]]
        worst_text = ", ".join(f"{w[0]} {w[1]:.2f}" for w in worst if w) or "n/a"
        lines.append(
            f"- `{case}`: `{' '.join(e['options'])}`; worst eval object "
            f"(per seed): {worst_text}"
        )
    return "\n".join(lines) + "\n"


def plot(runs: dict[str, list[RunFolder]], report: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (curves, bars) = plt.subplots(1, 2, figsize=(13, 4.5))
    for case, folders in runs.items():
        for i, run in enumerate(folders):
            steps, values = read_greedy_curve(run.path)
            style = "-" if case == report["baseline"] else "--"
            curves.plot(
                steps, values, style, marker=".", label=case if i == 0 else None
            )
    curves.axhline(report["stay_below_px"], color="grey", lw=0.8)
    curves.set_yscale("log")
    curves.set_xlabel("training step")
    curves.set_ylabel("greedy e_p (px), training objects")
    curves.set_title("Greedy learning curves")
    curves.legend(fontsize=7)
    names = list(report["cases"])
    width = 0.8 / len(SETS)
    for k, s in enumerate(SETS):
        heights = [report["cases"][c]["final"][s] or 0.0 for c in names]
        bars.bar(np.arange(len(names)) + k * width, heights, width, label=s)
    bars.set_xticks(np.arange(len(names)) + width, names, rotation=30, ha="right")
    bars.set_ylabel("final mean e_p (px)")
    bars.set_title("Algorithm 2, per object set")
    bars.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "levers.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    args = parse(Options, argv, description=__doc__)
    runs = find_runs(args.sweep_dir)
    if not runs:
        raise SystemExit(f"no finished lever runs under {args.sweep_dir}")
    report = summarise(runs, args)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "report.json").write_text(json.dumps(report, indent=2))
    (args.out / "report.md").write_text(markdown(report))
    plot(runs, report, args.out)
    print(markdown(report))
    return report


if __name__ == "__main__":
    main()
