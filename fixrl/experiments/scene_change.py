"""What a change of scene does to the detector and the learner: the summaries that
the detection study (``studies/scene_change_detection.py``) and the learner runs'
report (``studies/changing_scene_report.py``) share.

A curve is a list of ``(step, value)`` points, the value a window's median detection
error near fixation. Around a change at step ``c``:

- the level before: the median of the points with ``c / 4 < step <= c`` (after the
  first quarter, where a learner still explores far from fixation);
- recovered at: the first point after ``c`` from which every later point stays
  within ``bound`` times that level (None: never);
- the peak after, and the last point.

A training log's detection median is written every few hundred steps, from few
near-fixation frames each; ``rolling_median`` first makes it a median over a span of
steps, as the detection study's windows are.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def recovery(
    points: Sequence[tuple[int, float]], change_at: int, bound: float
) -> dict[str, float | int | None]:
    """The level before the change, the peak after it, the last value and the
    recovery step of one curve (see the module's docstring)."""
    before = [v for s, v in points if change_at / 4 < s <= change_at]
    after = [(s, v) for s, v in points if s > change_at]
    level = float(np.median(before)) if before else None
    recovered = None
    if level is not None:
        for i, (step, _) in enumerate(after):
            if all(v <= bound * level for _, v in after[i:]):
                recovered = step
                break
    return {
        "median_before_px": level,
        "peak_after_px": max((v for _, v in after), default=None),
        "median_end_px": after[-1][1] if after else None,
        "recovered_at_step": recovered,
        "steps_to_recover": None if recovered is None else recovered - change_at,
    }


def rolling_median(
    points: Sequence[tuple[int, float]], span: int
) -> list[tuple[int, float]]:
    """Each point's value replaced by the median of the values logged in the
    ``span`` steps up to it (itself included)."""
    steps = np.asarray([s for s, _ in points])
    values = np.asarray([v for _, v in points], dtype=float)
    out = []
    for step in steps:
        inside = (steps > step - span) & (steps <= step)
        out.append((int(step), float(np.median(values[inside]))))
    return out
