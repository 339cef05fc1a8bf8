"""Table II's figures from the statistics: Fig. 8 (learning curves), Fig. 9 (CDF of
the final error) and the per-object error of each case."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fixrl.evaluation.episodes import (
    error_cdf,
)
from fixrl.experiments.table2_stats import SETS, load_errors

MAX_PLOT_POINTS = 2000


def plot_fig8(curves: dict, reach_px: float, oracle: dict | None, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8))
    for case, c in curves.items():
        every = max(1, len(c["steps"]) // MAX_PLOT_POINTS)
        x, s = c["steps"][::every], c["smooth"][:, ::every]
        (line,) = ax.plot(x, s.mean(0), label=f"{case} (seeds: {len(s)})")
        ax.fill_between(x, s.min(0), s.max(0), color=line.get_color(), alpha=0.2)
    ax.axhline(reach_px, color="gray", ls=":", lw=1, label=f"{reach_px:g} px")
    if oracle:
        floor = np.mean([oracle[s]["mean_px"] for s in SETS])
        ax.axhline(floor, color="k", ls="--", lw=1, label="IK oracle floor")
    ax.set_xlabel("training step")
    ax.set_ylabel("e_p (px), smoothed")
    ax.set_title("Fig. 8: fixation error over training (mean, min-max over seeds)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig9(
    runs: dict[str, list[Path]], path: Path, sets: tuple[str, ...] = SETS
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(sets), figsize=(4.5 * len(sets), 3.6), sharey=True, squeeze=False
    )
    axes = axes[0]
    for ax, object_set in zip(axes, sets, strict=True):
        for case, dirs in runs.items():
            pooled = np.concatenate([load_errors(d, object_set) for d in dirs])
            x, pct = error_cdf(pooled)
            ax.step(np.r_[0.0, x], np.r_[0.0, pct], where="post", label=case)
        ax.set_title(f"{object_set} set")
        ax.set_xlabel("e_p (px)")
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
    _save_panels(
        fig,
        axes,
        "P(e_p^D < e_p) (%)",
        "Fig. 9: CDF of the final fixation error (episodes pooled over seeds)",
        path,
    )


def _save_panels(fig, axes, ylabel: str, title: str, path: Path) -> None:
    """The per-set panel figures' common ending: labels, legend, title, save."""
    import matplotlib.pyplot as plt

    axes[0].set_ylabel(ylabel)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_per_object(table: dict, cases: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(table)
    widths = [max(1, len(table[s])) for s in sets]
    fig, axes = plt.subplots(
        1,
        len(sets),
        figsize=(5 * len(sets), 3.8),
        sharey=True,
        squeeze=False,
        gridspec_kw={"width_ratios": widths},
    )
    axes = axes[0]
    bar = 0.8 / max(1, len(cases))
    for ax, object_set in zip(axes, sets, strict=True):
        names = list(table[object_set])
        x = np.arange(len(names))
        for i, case in enumerate(cases):
            ax.bar(
                x + (i - (len(cases) - 1) / 2) * bar,
                [table[object_set][n].get(case, np.nan) for n in names],
                bar,
                label=case,
            )
        ax.set_xticks(x, [n.replace("_", "\n") for n in names], fontsize=7)
        ax.set_title(f"{object_set} set")
        ax.grid(axis="y", alpha=0.3)
    _save_panels(
        fig,
        axes,
        "mean final e_p (px)",
        "Final fixation error per object (averaged over seeds)",
        path,
    )
