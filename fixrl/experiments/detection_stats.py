"""Statistics of a detector's errors against the true projection (Fig. 6).

Shared by the detection benchmarks (``studies/detection_noise.py``,
``detection_study.py``, ``filter_report.py``) so that they count impulses alike.
"""

from __future__ import annotations

import numpy as np

from fixrl.constants import DETECTION_IMPULSE_PX as IMPULSE_PX

__all__ = ["IMPULSE_PX", "error_stats", "spearman"]


def error_stats(err: np.ndarray) -> dict:
    """Median, mean, p90 and impulse rate of detection errors (px)."""
    if err.size == 0:
        return {"n": 0}
    return {
        "n": int(err.size),
        "median_px": float(np.median(err)),
        "mean_px": float(err.mean()),
        "p90_px": float(np.percentile(err, 90)),
        "impulse_rate": float((err > IMPULSE_PX).mean()),
    }


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of two equal-length samples (ties: mean ranks)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or x.size < 3:
        raise ValueError(
            f"spearman needs two 1-D samples of one length >= 3, got {x.shape} "
            f"and {y.shape}"
        )

    def ranks(v: np.ndarray) -> np.ndarray:
        order = np.argsort(v, kind="stable")
        r = np.empty(v.size)
        r[order] = np.arange(v.size, dtype=float)
        for value in np.unique(v):  # ties share their mean rank
            tied = v == value
            r[tied] = r[tied].mean()
        return r

    rx, ry = ranks(x), ranks(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    denom = np.sqrt((rx**2).sum() * (ry**2).sum())
    return float((rx * ry).sum() / denom) if denom else float("nan")
