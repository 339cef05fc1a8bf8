"""Oracle coverage: the floor of e_p (eq. 11) over random placements.

    python studies/oracle_floor.py [--n 2000] [--seed 0]

For ``n`` random placements of each set (training and test), the head is moved to
the exact inverse-kinematics configuration (``fixrl.envs.geometry.fixating_joints``)
and e_p is measured (``fixrl.envs.oracle.oracle_floor``, shared with the ablation
report). Prints ONE JSON line per run with, per set, the fraction of
placements with e_p < 2 px, the mean and max e_p, and how many oracle
configurations the joint limits clamped (should be 0: the joint limits and the
placement region of ``HeadConfig`` are chosen together) and the smallest distance
of an oracle joint to its limit. No rendering: geometry only.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from fixrl.cli import parse
from fixrl.envs.oracle import oracle_floor
from fixrl.options import NonNegativeInt, PositiveInt


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/oracle_floor.py``."""

    n: PositiveInt = 2000
    """Placements per set."""
    seed: NonNegativeInt = 0
    """Seed of the placements."""


def main(argv: list[str] | None = None) -> dict:
    args = parse(Options, argv, description=__doc__.split("\n\n")[0])
    result = {name: oracle_floor(name, args.n, args.seed) for name in ("train", "test")}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
