"""Statistics of a detector's errors against the true projection (Fig. 6).

Shared by the detection benchmarks (``benchmarks/detection_noise.py``,
``detection_study.py``, ``filter_report.py``) so that they count impulses alike.
"""

from __future__ import annotations

import numpy as np

IMPULSE_PX = 20.0
"""An "impulse": a detection at least this far (200 x 200 pixels) from the truth."""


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
