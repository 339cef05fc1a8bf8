"""Learner runs through a change of scene, side by side: final e_p, the detector's
recovery near fixation, and the GP filter's drop rate, with the change marked.

    python studies/changing_scene_report.py \
        --runs no_change=runs/light_none frozen=runs/light_frozen \
               adaptive=runs/light_adaptive repretrain=runs/light_repretrain \
        --out docs/results/changing_scene/light

Each ``ARM=FOLDER`` is a finished run of ``recipes/ddpg_filtered.py``; the change
steps are read from the first changed run's ``scene_changes``. Per arm:

- the final e_p of Algorithm 2 on each evaluated set (the evaluation runs in the
  last scene), and its ratio to ``--reference``'s (the run without the change);
- the logged ``detection_near_px`` (the detector near fixation, against the
  truth), as a rolling median over ``--smooth-steps``, around the first change:
  its level before, peak and recovery within ``--bound``
  (``fixrl.experiments.scene_change.recovery``);
- the GP filter's drop rate before and after the change (from the cumulative
  ``transitions_filtered_out``);
- for every arm, changed or not, the detection median near fixation and the GP
  filter's drop rate over the last ``--late-fraction`` of training, and the final
  e_p per object beside the reference's mean for that object.

Runs without a change (e.g. a cluttered table against the paper's) are compared the
same way, with ``--within`` as their target.

Arms named ``NAME`` and ``NAME_s<k>`` form the group NAME (seeds of one arm). Each
group's mean final e_p is compared with the reference group's, with a 95 % interval
on the ratio from a bootstrap over seeds, then episodes
(``fixrl.experiments.table2_stats.bootstrap_means``), and where that interval lies
against the target (inside, outside, straddles).

Writes ``report.json``, ``report.md`` and ``changing_scene.png`` (the greedy and
the smoothed training e_p, the detection median and the drop rate against the
training step).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np

from fixrl.cli import parse, usage_error
from fixrl.config.scene_options import parse_scene_changes
from fixrl.experiments.report import export_run
from fixrl.experiments.scene_change import recovery, rolling_median
from fixrl.experiments.table2_stats import bootstrap_means, percentile_interval
from fixrl.options import (
    NON_EMPTY,
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    Range,
)
from fixrl.training.learning_curve import (
    episode_final_errors,
    exponential_smoothing,
    read_scalar_csv,
)
from fixrl.training.logs import GREEDY_KEY
from fixrl.training.run_folder import PER_OBJECT, TABLE, RunFolder

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/changing_scene_report.py``."""

    runs: Annotated[tuple[str, ...], NON_EMPTY]
    """ARM=FOLDER words, one per finished run."""
    out: Path = Path("docs/results/changing_scene/light")
    """Folder of report.json, report.md and changing_scene.png."""
    reference: str = "no_change"
    """The arm(s) without the change (this name, or this name + "_..." for more
    seeds), whose mean final e_p the others are compared to."""
    bound: PositiveFloat = 1.5
    """Recovered: the detection median back within this factor of its level."""
    smooth_steps: PositiveInt = 1000
    """The logged detection median is a rolling median over this many steps before
    its recovery is read (``fixrl.experiments.scene_change.rolling_median``)."""
    within: NonNegativeFloat = 0.2
    """The target: final e_p within this fraction of the reference's (0: no worse
    than the reference)."""
    late_fraction: Annotated[float, Range(0, 1, low_open=True)] = 1 / 3
    """The detection median "late" is read over this last fraction of training."""
    export: Path | None = None
    """Copy each run's logs and evaluation here first (``export_run``: no
    checkpoint), and report from the copies (e.g. docs/results/.../runs); a run
    already under docs/results/ is read where it is."""


def read_runs(words: tuple[str, ...]) -> dict[str, RunFolder]:
    runs = {}
    for word in words:
        arm, sep, folder = word.partition("=")
        if not sep or not arm:
            usage_error(Options, f"--runs {word!r} must be ARM=FOLDER")
        run = RunFolder(Path(folder))
        if not run.finished():
            usage_error(
                Options,
                f"--runs {word!r}: {folder} holds no finished run (trained and "
                "evaluated); finish it with recipes/ddpg_filtered.py --resume",
            )
        runs[arm] = run
    return runs


def exported(run: RunFolder, dest: Path) -> RunFolder:
    """The run's copy in ``dest`` (made now), or the run itself when it already
    lies in the repository's docs/results/."""
    if RESULTS in run.path.resolve().parents:
        return run
    return RunFolder(export_run(run.path, dest))


def change_steps(runs: dict[str, RunFolder]) -> list[int]:
    for run in runs.values():
        changes = parse_scene_changes(run.read_config().get("scene_changes", ()))
        if changes:
            return [c.at_step for c in changes]
    return []


def drop_rate(run: RunFolder, lo: int, hi: int) -> float | None:
    """Transitions the filter dropped per env step between steps ``lo`` and ``hi``
    (the logged cumulative count's increase over the steps)."""
    steps, dropped = read_scalar_csv(run.scalar("transitions_filtered_out"))
    inside = (steps >= lo) & (steps <= hi)
    if inside.sum() < 2:
        return None
    s, d = steps[inside], dropped[inside]
    return float((d[-1] - d[0]) / (s[-1] - s[0]))


def late_detection(run: RunFolder, cfg: dict, fraction: float) -> float | None:
    """The median of the logged near-fixation detection error over the last
    ``fraction`` of the run's steps (None where nothing was logged there)."""
    steps, medians = read_scalar_csv(run.scalar("detection_near_px"))
    late = medians[steps >= (1 - fraction) * cfg["total_steps"]]
    late = late[np.isfinite(late)]
    return float(np.median(late)) if len(late) else None


def object_ratios(arms: dict, references: list[str]) -> dict:
    """Per set and object: each arm's final mean e_p over the references' mean."""
    out: dict = {}
    for arm, entry in arms.items():
        for s, objects in entry.get("per_object", {}).items():
            for name, value in objects.items():
                levels = [
                    arms[r]["per_object"][s][name]
                    for r in references
                    if name in arms[r].get("per_object", {}).get(s, {})
                ]
                if levels:
                    ratio = value / float(np.mean(levels))
                    out.setdefault(arm, {}).setdefault(s, {})[name] = ratio
    return out


def groups_of(arms) -> dict[str, list[str]]:
    """Arm names by group: ``NAME`` and ``NAME_s<k>`` are seeds of NAME."""
    out: dict[str, list[str]] = {}
    for arm in arms:
        out.setdefault(re.sub(r"_s\d+$", "", arm), []).append(arm)
    return out


def group_ratios(runs: dict[str, RunFolder], args: Options) -> dict:
    """Each group's mean final e_p over the reference group's, per set, with its
    bootstrap interval and verdict against ``1 + args.within``."""
    groups = groups_of(runs)
    if args.reference not in groups:
        return {}
    dirs = {g: [runs[a].path for a in arms] for g, arms in groups.items()}
    sets = tuple(
        s
        for s in ("train", "test", "eval")
        if all(runs[a].errors(s).exists() for a in runs)
    )
    boot = bootstrap_means(dirs, sets=sets)
    final = {a: json.loads((r.evaluation / TABLE).read_text()) for a, r in runs.items()}
    out = {}
    for group, arms in groups.items():
        entry = {"arms": arms, "ratio": {}, "ratio_ci95": {}, "verdict": {}}
        for s in sets:
            means = [final[a][s]["mean"] for a in arms]
            level = [final[a][s]["mean"] for a in groups[args.reference]]
            entry["ratio"][s] = float(np.mean(means) / np.mean(level))
            lo, hi = percentile_interval(boot[s][group] / boot[s][args.reference])
            entry["ratio_ci95"][s] = [lo, hi]
            bound = 1 + args.within
            entry["verdict"][s] = (
                "inside" if hi <= bound else "outside" if lo > bound else "straddles"
            )
        out[group] = entry
    return out


def summarise(runs: dict[str, RunFolder], args: Options) -> dict:
    changes = change_steps(runs)
    first = changes[0] if changes else None
    out = {
        "change_steps": changes,
        "bound": args.bound,
        "smooth_steps": args.smooth_steps,
        "arms": {},
    }
    for arm, run in runs.items():
        cfg = run.read_config()
        table = json.loads((run.evaluation / TABLE).read_text())
        entry = {
            "folder": str(run.path),
            "total_steps": cfg["total_steps"],
            "seed": cfg["seed"],
            "scene": list(cfg.get("scene", ())),
            "scene_changes": list(cfg.get("scene_changes", ())),
            "adapt_background": cfg.get("adapt_background", False),
            "repretrain_on_change": cfg.get("repretrain_on_change", False),
            "final": {s: {"mean": v["mean"], "n": v["n"]} for s, v in table.items()},
            "detection_late_px": late_detection(run, cfg, args.late_fraction),
            "dropped_late_per_step": drop_rate(
                run, (1 - args.late_fraction) * cfg["total_steps"], cfg["total_steps"]
            ),
        }
        per_object = run.evaluation / PER_OBJECT
        if per_object.exists():
            entry["per_object"] = {
                s: {name: v["mean"] for name, v in objects.items()}
                for s, objects in json.loads(per_object.read_text()).items()
            }
        if first is not None:
            steps, medians = read_scalar_csv(run.scalar("detection_near_px"))
            points = list(zip(steps.tolist(), medians.tolist(), strict=True))
            smooth = rolling_median(points, args.smooth_steps)
            entry["detection"] = recovery(smooth, first, args.bound)
            entry["dropped_per_step"] = {
                "before": drop_rate(run, first // 4, first),
                "after": drop_rate(run, first, cfg["total_steps"]),
            }
        out["arms"][arm] = entry
    names = [
        name
        for name in out["arms"]
        if name == args.reference or name.startswith(args.reference + "_")
    ]
    references = [out["arms"][name] for name in names]
    if references:
        sets = set.intersection(*(set(a["final"]) for a in references))
        level = {
            s: float(np.mean([a["final"][s]["mean"] for a in references])) for s in sets
        }
        out["reference"] = {"arms": len(references), "final_mean": level}
        for entry in out["arms"].values():
            entry["ratio_to_reference"] = {
                s: entry["final"][s]["mean"] / level[s]
                for s in entry["final"]
                if s in level
            }
            entry["within_target"] = all(
                r <= 1 + args.within for r in entry["ratio_to_reference"].values()
            )
        out["object_ratio_to_reference"] = object_ratios(out["arms"], names)
    out["groups"] = group_ratios(runs, args)
    return out


def markdown(report: dict, args: Options) -> str:
    found = {s for a in report["arms"].values() for s in a["final"]}
    sets = [s for s in ("train", "test") if s in found] + sorted(
        found - {"train", "test"}
    )
    if report["change_steps"]:
        head = (
            f"Scene changes at steps {report['change_steps']}; the evaluation runs "
            "in the last scene."
        )
    else:
        head = "No run changes its scene; each is evaluated in its own scene."
    lines = [
        head + " One run per arm (see `report.json` for the seeds).",
        "",
        "| arm | steps | "
        + " | ".join(f"final e_p {s} (px)" for s in sets)
        + f" | ratio to {args.reference} | detection before / peak / end (px) "
        "| steps to recover | dropped per step before / after "
        f"| last {args.late_fraction:.0%} of steps: detection (px) / dropped per "
        "step |",
        "|---" * (7 + len(sets)) + "|",
    ]
    reference = report.get("reference")
    if reference is not None:
        level = ", ".join(
            f"{s} {v:.2f}" for s, v in sorted(reference["final_mean"].items())
        )
        lines[2:2] = [
            f"Reference ({args.reference}): the mean final e_p of "
            f"{reference['arms']} run(s) without the change: {level} px.",
            "",
        ]

    def fmt(v, spec=".2f"):
        return "–" if v is None else format(v, spec)

    for arm, a in report["arms"].items():
        ratio = a.get("ratio_to_reference", {})
        d = a.get("detection", {})
        dropped = a.get("dropped_per_step", {})
        lines.append(
            f"| {arm} | {a['total_steps']} | "
            + " | ".join(
                (fmt(a["final"][s]["mean"]) if s in a["final"] else "–") for s in sets
            )
            + " | "
            + " / ".join(fmt(ratio.get(s)) for s in sets)
            + f" | {fmt(d.get('median_before_px'))} / {fmt(d.get('peak_after_px'))}"
            f" / {fmt(d.get('median_end_px'))} | {fmt(d.get('steps_to_recover'), 'd')}"
            f" | {fmt(dropped.get('before'), '.3f')} / "
            f"{fmt(dropped.get('after'), '.3f')} | {fmt(a['detection_late_px'])} / "
            f"{fmt(a['dropped_late_per_step'], '.3f')} |"
        )
    groups = {g: e for g, e in report.get("groups", {}).items() if g != args.reference}
    if groups:
        lines += [
            "",
            f"Seeds pooled (arms NAME and NAME_s<k>): the group's mean final e_p over "
            f"{args.reference}'s, with its 95 % interval (bootstrap over seeds, then "
            f"episodes) against the target ratio {1 + args.within:.2f}:",
            "",
            "| group | seeds | " + " | ".join(f"ratio {s} [95 %]" for s in sets) + " |",
            "|---" * (2 + len(sets)) + "|",
        ]
        for g, e in groups.items():
            cells = [
                f"{e['ratio'][s]:.2f} [{e['ratio_ci95'][s][0]:.2f}, "
                f"{e['ratio_ci95'][s][1]:.2f}] {e['verdict'][s]}"
                if s in e["ratio"]
                else "–"
                for s in sets
            ]
            lines.append(f"| {g} | {len(e['arms'])} | " + " | ".join(cells) + " |")
    ratios = report.get("object_ratio_to_reference", {})
    worst = [
        (arm, s, max(objects.items(), key=lambda kv: kv[1]))
        for arm, by_set in ratios.items()
        if arm in report["arms"] and not arm.startswith(args.reference)
        for s, objects in by_set.items()
    ]
    if worst:
        lines += [
            "",
            f"Per object (`report.json`, `object_ratio_to_reference`): the final mean "
            f"e_p over {args.reference}'s mean for that object; the worst per arm and "
            "set:",
            "",
            "| arm | set | worst object | ratio | objects above the target |",
            "|---|---|---|---|---|",
        ]
        for arm, s, (name, ratio) in worst:
            above = sum(r > 1 + args.within for r in ratios[arm][s].values())
            lines.append(
                f"| {arm} | {s} | {name} | {ratio:.2f} | {above} of "
                f"{len(ratios[arm][s])} |"
            )
    return "\n".join(lines) + "\n"


def plot(runs: dict[str, RunFolder], report: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.5), sharex=True)
    for i, (arm, run) in enumerate(runs.items()):
        colour = f"C{i}"
        cfg = run.read_config()
        steps, errors = episode_final_errors(run.curve, cfg["episode_steps"])
        if len(steps):
            axes[0].plot(
                steps, exponential_smoothing(errors), color=colour, lw=0.8, alpha=0.6
            )
        g_steps, greedy = read_scalar_csv(run.scalar(GREEDY_KEY))
        axes[0].plot(g_steps, greedy, "o-", color=colour, ms=3, label=arm)
        d_steps, detection = read_scalar_csv(run.scalar("detection_near_px"))
        if len(d_steps):
            points = list(zip(d_steps.tolist(), detection.tolist(), strict=True))
            smooth = rolling_median(points, report["smooth_steps"])
            axes[1].plot(*zip(*smooth, strict=True), color=colour, lw=0.8, label=arm)
        f_steps, dropped = read_scalar_csv(run.scalar("transitions_filtered_out"))
        if len(f_steps) > 1:
            rate = np.diff(dropped) / np.diff(f_steps)
            axes[2].plot(f_steps[1:], 100 * rate, color=colour, lw=0.8, label=arm)
    panels = (  # (y label, title): short labels, so that they do not overlap
        ("e_p (px)", "fixation error: greedy (dots), training (line)"),
        ("detection (px)", "the detector near fixation: rolling median"),
        ("drops (%)", "the GP filter's drop rate"),
    )
    for ax, (label, title) in zip(axes, panels, strict=True):
        for step in report["change_steps"]:
            ax.axvline(step, color="k", ls="--", lw=0.8)
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    axes[1].set_yscale("log")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel(
        "training step (the scene changes at the dashed line)"
        if report["change_steps"]
        else "training step"
    )
    fig.tight_layout()
    fig.savefig(out / "changing_scene.png", dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    args = parse(Options, argv, description=__doc__.split("\n\n")[0])
    runs = read_runs(args.runs)
    if args.export is not None:
        runs = {arm: exported(run, args.export) for arm, run in runs.items()}
    report = summarise(runs, args)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (args.out / "report.md").write_text(markdown(report, args))
    plot(runs, report, args.out)
    print(markdown(report, args))
    return report


if __name__ == "__main__":
    main()
