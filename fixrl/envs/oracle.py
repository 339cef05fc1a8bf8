"""The geometric oracle: e_p (eq. 11) at the exact inverse-kinematics fixation.

The floor of e_p that any learned policy is compared with (the ablation report draws
it under Fig. 8 and beside Table II): for random placements of an object set the head
is moved to ``fixrl.envs.geometry.fixating_joints`` and e_p is measured. Geometry
only, no rendering.
"""

from __future__ import annotations

import numpy as np

from fixrl.envs.geometry import fixating_joints
from fixrl.envs.simulator import StereoHeadSim

FIXATED_PX = 2.0  # "fixated": e_p below 2 px


def oracle_floor(object_set: str, n: int, seed: int) -> dict:
    """e_p at the oracle configuration for ``n`` random placements of ``object_set``.

    Returns the fraction of placements with e_p < ``FIXATED_PX``, the mean and max
    e_p (px, 200 x 200 frame), how many oracle configurations the joint limits clamped
    (0 expected: the limits and the placement region of ``HeadConfig`` are chosen
    together) and the smallest distance of an oracle joint to its limit (deg).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1 placement, got {n}")
    sim = StereoHeadSim(object_set)
    rng = np.random.default_rng(seed)
    errors, clamped, margin = np.empty(n), 0, np.inf
    for i in range(n):
        sim.place_object(rng)
        raw = fixating_joints(sim.object_position, *sim.optical_centres())
        applied = sim.set_joints(raw)
        clamped += int(not np.allclose(applied, raw, rtol=0, atol=1e-12))
        margin = min(margin, np.min(raw - sim.joint_low), np.min(sim.joint_high - raw))
        errors[i] = sim.fixation_error_px()
    return {
        "n": n,
        "frac_below_2px": float(np.mean(errors < FIXATED_PX)),
        "mean_px": float(errors.mean()),
        "max_px": float(errors.max()),
        "n_clamped": clamped,
        "min_limit_margin_deg": float(np.degrees(margin)),
    }
