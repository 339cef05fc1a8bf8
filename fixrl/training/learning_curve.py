"""One run's Fig. 8: e_p at the end of each training episode, and a smoothed line.

Read from the run's per-step e_p file (``fixation_error.csv``). Episodes last exactly
``episode_steps`` steps from step 1 (they end by truncation only, and checkpoints fall
on episode boundaries), so episode k ends at step k * episode_steps. Smoothing the
episodes' final errors, not the per-step e_p, keeps the curve free of the spikes of
each episode's restart from s_0.
"""

from __future__ import annotations

import csv
import gzip
from pathlib import Path

import numpy as np

SMOOTHING = 0.05  # weight of the newest episode in the smoothed line (~20 episodes)


def steps_to_reach(
    steps: np.ndarray, errors: np.ndarray, threshold: float, alpha: float = 0.01
) -> int | None:
    """First step at which the exponentially smoothed e_p curve is <= threshold."""
    smooth = exponential_smoothing(errors, alpha)
    below = np.nonzero(smooth <= threshold)[0]
    return int(steps[below[0]]) if below.size else None


def exponential_smoothing(values: np.ndarray, alpha: float = 0.01) -> np.ndarray:
    """s_t = alpha x_t + (1 - alpha) s_{t-1}, as for the curves of Fig. 8."""
    out = np.empty(len(values))
    s = float(values[0]) if len(values) else 0.0
    for i, v in enumerate(values):
        s = alpha * float(v) + (1 - alpha) * s
        out[i] = s
    return out


def episode_final_errors(
    errors_csv: Path, episode_steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """(steps, e_p) at the last step of every complete episode in ``errors_csv``
    (plain, or the gzip copy of ``docs/results/``)."""
    if episode_steps < 1:
        raise ValueError(f"episode_steps must be >= 1, got {episode_steps}")
    steps, errors = [], []
    opener = gzip.open if Path(errors_csv).suffix == ".gz" else open
    with opener(errors_csv, "rt", newline="") as f:
        for row in csv.reader(f):
            if len(row) == 2 and row[0].isdigit() and int(row[0]) % episode_steps == 0:
                steps.append(int(row[0]))
                errors.append(float(row[1]))
    return np.asarray(steps, dtype=int), np.asarray(errors, dtype=float)


def plot_learning_curve(
    errors_csv: Path,
    episode_steps: int,
    out: Path,
    title: str = "",
    smoothing: float = SMOOTHING,
    greedy_csv: Path | None = None,
) -> int:
    """Write the PNG ``out``; returns the number of episodes drawn. ``greedy_csv``
    (step, mean greedy e_p rows), when it exists, adds the greedy curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps, errors = episode_final_errors(errors_csv, episode_steps)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    if steps.size:
        ax.scatter(
            steps,
            errors,
            s=4,
            alpha=0.3,
            color="tab:blue",
            lw=0,
            label="e_p at the end of an episode",
        )
        ax.plot(
            steps,
            exponential_smoothing(errors, smoothing),
            color="tab:red",
            label=f"smoothed (exponential, weight {smoothing})",
        )
    greedy = read_scalar_csv(greedy_csv)
    if greedy[0].size:
        ax.plot(*greedy, "k.-", lw=1, ms=5, label="greedy, fixed episodes")
    if steps.size or greedy[0].size:
        ax.legend(fontsize=8)
    ax.set_xlabel("training step")
    ax.set_ylabel("fixation error e_p (px)")
    ax.set_title(
        f"Fig. 8: {title or Path(errors_csv).parent.name} ({steps.size} episodes)",
        fontsize=10,
    )
    # log scale: the last pixels of precision are what runs differ in, under the
    # first episodes' hundreds of px
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return int(steps.size)


def read_scalar_csv(path: Path | None) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of a metric scalar CSV (no header); empty when absent."""
    if path is None or not Path(path).is_file():
        return np.empty(0, dtype=int), np.empty(0)
    rows = [r.split(",") for r in Path(path).read_text().split() if r[:1].isdigit()]
    return (
        np.asarray([int(r[0]) for r in rows], dtype=int),
        np.asarray([float(r[1]) for r in rows]),
    )
