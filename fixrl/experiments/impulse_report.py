"""The controlled impulse study's report (beyond the paper).

Runs of the learner with ``--detection exact --impulse-rate R [--impulse-run-length
L]`` learn from the true projection corrupted by ``ImpulseNoise`` at a known rate, so
the worth of the GP filter is measured without the detector's own noise. Each run's
``config.json`` says what it is (rate, run length, reward, the filter's test); the
report needs no case names. Per (run length, rate) it gives:

- the final e_p (eq. 11) of each rule, averaged over seeds: ``noisy`` (r_w, every
  transition kept), ``filtered`` (r_wf, the paper's test) and ``two_step`` (r_wf with
  the two-step test, ``--filter-two-step``);
- noisy / filtered and noisy / two_step, with 95 % bootstrap intervals over seeds and
  episodes (``bootstrap_means``);
- the filter's precision and recall against the known impulses over the whole run
  (the last ``filter_precision`` / ``filter_recall`` the learner logged; the noisy
  case's filter judges without dropping, so it is scored too);
- noisy / clean: the noisy rule at the rate over the noisy rule at rate 0 (the exact
  reward, nothing dropped): what the impulses cost the learner, so the most a perfect
  filter could give;
- the critic's loss at the end of training (the median of ``loss_value`` over the last
  fifth of the logged updates): the channel through which isolated impulses act, since
  they leave the expected reward's ranking of actions unchanged.

Writes ``impulse_study.json``, ``impulse_study.md`` and ``impulse_study.png``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fixrl.evaluation.episodes import fixation_stats
from fixrl.experiments.report import (
    CI_LEVEL,
    SETS,
    bootstrap_means,
    finished,
    load_errors,
    percentile_interval,
)
from fixrl.training.learning_curve import read_scalar_csv
from fixrl.training.run_folder import RunFolder

RULES = ("noisy", "filtered", "two_step")
FILTER_METRICS = ("filter_precision", "filter_recall", "transitions_filtered_out")
TARGETS = {"noisy_over_filtered": 1.5, "recall": 0.8, "precision": 0.5, "rate": 0.015}
"""The study's targets at "3 %" isolated impulses, the paper's figure: 3 % of the
samples, i.e. 1.5 % per camera (``corrupted_share``); the study also runs 3 % per
camera."""


def corrupted_share(rate: float, n_cameras: int = 2) -> float:
    """The long-run share of transitions whose reward reads an impulse when each
    camera's detection is one with probability ``rate``, independently."""
    return 1.0 - (1.0 - rate) ** n_cameras


def _scalar(run_dir: Path, name: str) -> np.ndarray | None:
    """The values of a logged scalar in step order; None when it was not logged."""
    _, values = read_scalar_csv(RunFolder(run_dir).scalar(name))
    return values if values.size else None


def _last_scalar(run_dir: Path, name: str) -> float | None:
    values = _scalar(run_dir, name)
    return None if values is None else float(values[-1])


def _tail_median(run_dir: Path, name: str, share: float = 0.2) -> float | None:
    """The median of the last ``share`` of a logged scalar (None when not logged)."""
    values = _scalar(run_dir, name)
    if values is None:
        return None
    return float(np.median(values[int((1.0 - share) * len(values)) :]))


def study_run(run_dir: Path) -> dict | None:
    """The study's description of a finished run; None for any other run."""
    if not finished(run_dir):
        return None
    cfg = RunFolder(run_dir).read_config()
    weak = cfg["reward"] in ("noisy", "filtered")
    if cfg["detection"] != "exact" or not weak:
        return None
    if cfg["reward"] == "noisy":
        rule = "noisy"
    else:
        rule = "two_step" if cfg["filter_two_step"] else "filtered"
    return {
        "run": run_dir.name,
        "dir": run_dir,
        "seed": int(cfg["seed"]),
        "rate": float(cfg["impulse_rate"]),
        "run_length": int(cfg["impulse_run_length"]),
        "rule": rule,
        "total_steps": int(cfg["total_steps"]),
        **{s: fixation_stats(load_errors(run_dir, s)) for s in SETS},
        "filter": {m: _last_scalar(run_dir, m) for m in FILTER_METRICS},
        "critic_loss": _tail_median(run_dir, "loss_value"),
    }


def impulse_study(run_dirs: list[Path], bootstrap: int = 2000) -> dict | None:
    """{"cells": [...], "steps", "seeds"}: one cell per (run length, rate); None
    when none of the runs is a study run."""
    runs = [r for r in (study_run(d) for d in run_dirs) if r is not None]
    if not runs:
        return None
    clean = sorted(
        (r for r in runs if r["rate"] == 0 and r["rule"] == "noisy"),
        key=lambda r: r["seed"],
    )
    clean_dirs = [r["dir"] for r in clean]
    clean_means = {
        s: float(np.mean([r[s]["mean"] for r in clean])) if clean else None
        for s in SETS
    }
    cells = []
    for length, rate in sorted({(r["run_length"], r["rate"]) for r in runs}):
        group = [r for r in runs if r["run_length"] == length and r["rate"] == rate]
        cell = {
            "run_length": length,
            "rate": rate,
            "corrupted_share": corrupted_share(rate),
            "rules": {},
        }
        dirs = {}
        for rule in RULES:
            mine = [r for r in group if r["rule"] == rule]
            mine.sort(key=lambda r: r["seed"])
            if not mine:
                continue
            dirs[rule] = [r["dir"] for r in mine]
            entry = {
                s: {
                    "mean": float(np.mean([r[s]["mean"] for r in mine])),
                    "mean_sd": float(np.std([r[s]["mean"] for r in mine])),
                    "median": float(np.mean([r[s]["median"] for r in mine])),
                    "episodes_per_seed": [r[s]["n"] for r in mine],
                }
                for s in SETS
            }
            filt = [r["filter"] for r in mine]
            for m in FILTER_METRICS:
                vals = [f[m] for f in filt if f[m] is not None]
                entry[m] = float(np.mean(vals)) if vals else None
            losses = [r["critic_loss"] for r in mine if r["critic_loss"] is not None]
            entry["critic_loss"] = float(np.mean(losses)) if losses else None
            entry["seeds"] = [r["seed"] for r in mine]
            entry["runs"] = [r["run"] for r in mine]
            cell["rules"][rule] = entry
        if clean_dirs and "noisy" in dirs and rate > 0:
            dirs["clean"] = clean_dirs
        boot = bootstrap_means(dirs, bootstrap) if bootstrap and dirs else None
        means = {
            rule: {s: e[s]["mean"] for s in SETS} for rule, e in cell["rules"].items()
        }
        means["clean"] = clean_means
        cell["ratios"] = {}
        for other in ("filtered", "two_step", "clean"):
            if "noisy" not in cell["rules"] or other not in dirs:
                continue
            cell["ratios"][f"noisy/{other}"] = {
                s: {
                    "value": means["noisy"][s] / means[other][s],
                    "interval": None
                    if boot is None
                    else percentile_interval(boot[s]["noisy"] / boot[s][other]),
                }
                for s in SETS
            }
        cells.append(cell)
    return {
        "cells": cells,
        "total_steps": sorted({r["total_steps"] for r in runs}),
        "seeds": sorted({r["seed"] for r in runs}),
        "targets": TARGETS,
    }


def _rate_label(rate: float) -> str:
    return f"{rate * 100:g} %"


def _plot_line(ax, cells: list[dict], value, style: str, **kwargs) -> None:
    """One line over the rates: ``value(cell)`` at each cell's position, skipping
    the cells where it is None."""
    pts = [(k, v) for k, c in enumerate(cells) if (v := value(c)) is not None]
    if pts:
        ax.plot(*zip(*pts, strict=True), style, marker="o", **kwargs)


def _value(rule: str, *path: str):
    """cell -> cell["rules"][rule][path...], None where the rule or value is absent."""

    def get(cell: dict):
        entry = cell["rules"].get(rule)
        for key in path:
            entry = None if entry is None else entry[key]
        return entry

    return get


def plot_impulse_study(study: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    lengths = sorted({c["run_length"] for c in study["cells"]})
    fig, axes = plt.subplots(
        len(lengths), 2, figsize=(11, 3.8 * len(lengths)), squeeze=False
    )
    colours = {"noisy": "tab:red", "filtered": "tab:blue", "two_step": "tab:green"}
    for i, length in enumerate(lengths):
        cells = [c for c in study["cells"] if c["run_length"] == length]
        rates = [c["rate"] for c in cells]
        x = np.arange(len(rates))
        kind = "isolated impulses" if length == 1 else f"impulses in runs of {length}"
        ax = axes[i, 0]
        for rule in RULES:
            for object_set, style in (("test", "-"), ("train", ":")):
                _plot_line(
                    ax,
                    cells,
                    _value(rule, object_set, "mean"),
                    style,
                    color=colours[rule],
                    label=f"{rule} ({object_set})",
                )
        ax.set(
            xticks=x,
            xticklabels=[_rate_label(r) for r in rates],
            xlabel="impulse rate per camera",
            ylabel="final mean e_p (px)",
            title=f"Final e_p, {kind}",
        )
        # log scale: a run that fails (tens of px) must not flatten the others
        ax.set_yscale("log")
        plain = matplotlib.ticker.FormatStrFormatter("%g")
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
        ax.grid(True, which="both", axis="y", lw=0.3, alpha=0.5)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        ax = axes[i, 1]
        for rule in ("filtered", "two_step", "noisy"):
            for metric, style in (("filter_precision", "-"), ("filter_recall", "--")):
                _plot_line(
                    ax,
                    cells,
                    _value(rule, metric),
                    style,
                    color=colours[rule],
                    label=f"{metric.split('_')[1]} ({rule})",
                )
        for target in (TARGETS["precision"], TARGETS["recall"]):
            ax.axhline(target, color="gray", lw=0.8, ls=":")
        ax.set(
            xticks=x,
            xticklabels=[_rate_label(r) for r in rates],
            ylim=(0, 1.02),
            xlabel="impulse rate per camera",
            ylabel="over the whole run",
            title=f"The filter against the known impulses, {kind}",
        )
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(value: float | None, digits: int = 2) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _e_p(cell: dict, rule: str) -> str:
    entry = cell["rules"].get(rule)
    if entry is None:
        return "-"
    return f"{entry['train']['mean']:.2f} / {entry['test']['mean']:.2f}"


def _ratio(cell: dict, name: str) -> str:
    r = cell["ratios"].get(name)
    if r is None:
        return "-"

    def one(s: str) -> str:
        lo_hi = r[s]["interval"]
        ci = "" if lo_hi is None else f" [{lo_hi[0]:.2f}, {lo_hi[1]:.2f}]"
        return f"{r[s]['value']:.2f}{ci}"

    return " / ".join(one(s) for s in SETS)


def _critic_losses(cell: dict) -> str:
    """The critic's final loss per rule, noisy / filtered / two-step."""
    return " / ".join(
        _fmt(cell["rules"][rule]["critic_loss"], 3) if rule in cell["rules"] else "-"
        for rule in RULES
    )


def _seed_counts(cell: dict) -> str:
    """Seeds per rule, noisy / filtered / two-step."""
    return " / ".join(
        str(len(cell["rules"][rule]["seeds"])) if rule in cell["rules"] else "-"
        for rule in RULES
    )


def _pr(cell: dict, rule: str) -> str:
    entry = cell["rules"].get(rule)
    if entry is None:
        return "-"
    precision, recall = entry["filter_precision"], entry["filter_recall"]
    return f"{_fmt(precision)} / {_fmt(recall)}"


def impulse_markdown(study: dict) -> str:
    steps = ", ".join(f"{s:,}" for s in study["total_steps"])
    lines = [
        "# The controlled impulse study",
        "",
        f"The exact detection corrupted by impulses at a known rate; {steps} training "
        f"steps per run, seeds {study['seeds']}. Final e_p in px (mean over the "
        "evaluation episodes, averaged over seeds; train / test). The ratios carry "
        f"their {CI_LEVEL:.0%} bootstrap interval over seeds and episodes. Precision "
        "and recall: the filter's decisions against the known impulses over the "
        "whole run (a noisy run's filter judges without dropping). Critic loss: the "
        "median of the critic's loss over the last fifth of training. Noisy / clean: "
        "the noisy rule at the rate over the noisy rule at rate 0 (the exact reward, "
        "nothing dropped), what the impulses cost the learner and so the most a "
        "perfect filter could give.",
        "",
        "| impulses | rate per camera (transitions) | noisy | filtered | two-step "
        "| noisy / filtered (train / test) | noisy / two-step (train / test) "
        "| noisy / clean (train / test) "
        "| filtered P / R | two-step P / R | critic loss (noisy / filtered / "
        "two-step) | seeds (noisy / filtered / two-step) | episodes per seed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in study["cells"]:
        episodes = sorted(
            {
                n
                for r in c["rules"].values()
                for s in SETS
                for n in r[s]["episodes_per_seed"]
            }
        )
        kind = "isolated" if c["run_length"] == 1 else f"runs of {c['run_length']}"
        lines.append(
            f"| {kind} | {_rate_label(c['rate'])} ({c['corrupted_share']:.1%}) | "
            f"{_e_p(c, 'noisy')} | "
            f"{_e_p(c, 'filtered')} | {_e_p(c, 'two_step')} | "
            f"{_ratio(c, 'noisy/filtered')} | {_ratio(c, 'noisy/two_step')} | "
            f"{_ratio(c, 'noisy/clean')} | "
            f"{_pr(c, 'filtered')} | {_pr(c, 'two_step')} | {_critic_losses(c)} | "
            f"{_seed_counts(c)} | "
            f"{', '.join(map(str, episodes))} |"
        )
    t = study["targets"]
    lines += [
        "",
        "The study's targets at the paper's 3 % of the samples, "
        f"{_rate_label(t['rate'])} isolated impulses per camera (and read at 3 % per "
        f"camera too): noisy / filtered >= {t['noisy_over_filtered']}, and the "
        f"filter's recall >= {t['recall']} at precision >= {t['precision']}. Rates are "
        "per camera; a transition's reward is corrupted when either camera's "
        "detection is, so 1.5 % per camera is 'about 3 % of the samples' (§II-C3).",
        "",
        "An isolated impulse does not depend on the state, so the expected noisy "
        "reward is an affine function of the exact one, (1 - rho) r + rho E[r_imp], "
        "for every object: it keeps the ranking of actions, and the filter can lower "
        "only the reward's variance (measured by `studies/reward_noise_shape.py`, "
        "docs/ablation.md).",
        "",
    ]
    return "\n".join(lines)


def write_impulse_report(report_dir: Path, run_dirs: list[Path]) -> dict | None:
    """The study's files in ``report_dir``; None (none written) without study runs."""
    study = impulse_study(run_dirs)
    if study is None:
        return None
    report_dir.mkdir(parents=True, exist_ok=True)
    plot_impulse_study(study, report_dir / "impulse_study.png")
    (report_dir / "impulse_study.md").write_text(impulse_markdown(study))
    (report_dir / "impulse_study.json").write_text(json.dumps(study, indent=2) + "\n")
    return study
