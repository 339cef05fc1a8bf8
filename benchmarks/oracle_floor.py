"""Oracle coverage: the floor of e_p (eq. 11) over random placements.

    python benchmarks/oracle_floor.py [--n 2000] [--seed 0]

For ``n`` random placements of each set (training and test), the head is moved to
the exact inverse-kinematics configuration (``fixrl.envs.geometry.fixating_joints``)
and e_p is measured. Prints ONE JSON line per run with, per set, the fraction of
placements with e_p < 2 px, the mean and max e_p, and how many oracle
configurations the joint limits clamped (should be 0: the joint limits and the
placement region of ``HeadConfig`` are chosen together) and the smallest distance
of an oracle joint to its limit. No rendering: geometry only.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from fixrl.envs import StereoHeadSim
from fixrl.envs.geometry import fixating_joints

THRESHOLD_PX = 2.0  # "fixated": e_p below 2 px


def oracle_floor(object_set: str, n: int, seed: int) -> dict:
    """e_p at the oracle configuration for ``n`` random placements of ``object_set``."""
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
        "frac_below_2px": float(np.mean(errors < THRESHOLD_PX)),
        "mean_px": float(errors.mean()),
        "max_px": float(errors.max()),
        "n_clamped": clamped,
        "min_limit_margin_deg": float(np.degrees(margin)),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=2000, help="placements per set")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    result = {name: oracle_floor(name, args.n, args.seed) for name in ("train", "test")}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
