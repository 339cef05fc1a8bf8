"""How much of the detector's image an object covers: the share of its pixels that
the object changes, per object set, with the head at its start pose and at fixation.

    python studies/object_footprint.py --out docs/results/changing_scene/footprint

It sizes what the adaptive background leaves out of its loss besides the detection's
disc (``--adapt-trim``): a share above every target's footprint keeps a target the
detection missed out of the loss. Each placement is rendered twice, with the object
and with the objects parked off the table (``Simulator.park_objects``), both
resized to the detector's side like its input (``cv2.INTER_AREA``); a pixel is
covered where the two differ by more than ``--threshold`` (sum over R, G, B, of
0-255 values). Writes ``footprint.json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
from tqdm import tqdm

from fixrl.cli import parse
from fixrl.constants import GRAY_SIZE
from fixrl.envs.stereo_fixation import StereoFixationEnv
from fixrl.options import NON_EMPTY, PositiveInt


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/object_footprint.py``."""

    sets: Annotated[tuple[str, ...], NON_EMPTY] = ("train", "test", "eval")
    """Object sets to measure."""
    placements: PositiveInt = 40
    """Placements per set and pose (start and fixation)."""
    size: PositiveInt = GRAY_SIZE
    """Side of the detector's image (50, the detector's input)."""
    threshold: PositiveInt = 10
    """Covered: the summed RGB difference exceeds this (0-255 scale)."""
    seed: int = 0
    out: Path = Path("docs/results/changing_scene/footprint")
    """Folder of footprint.json."""


def footprint(env: StereoFixationEnv, size: int, threshold: int) -> float:
    """The share of the left camera's ``size`` x ``size`` image that the object
    covers now (the objects are parked afterwards)."""
    sim = env.sim

    def small():
        return cv2.resize(sim.render()[0], (size, size), interpolation=cv2.INTER_AREA)

    with_object = small().astype(np.int32)
    sim.park_objects()
    empty = small().astype(np.int32)
    return float((np.abs(with_object - empty).sum(-1) > threshold).mean())


def measure(opts: Options) -> dict:
    """Per set and pose: the median and largest footprint, and per object the
    largest."""
    out = {}
    for name in opts.sets:
        env = StereoFixationEnv(name, seed=opts.seed)
        rows = {"start": [], "fixation": []}
        for i in tqdm(range(opts.placements), desc=name, leave=False):
            for pose, shares in rows.items():
                env.set_seed(opts.seed + i, static_seed=True)  # the same placement
                env.reset()
                if pose == "fixation":
                    env.set_joints(env.sim.oracle_joints())
                obj = env.sim.objects[env.sim.object_index].name
                shares.append((obj, footprint(env, opts.size, opts.threshold)))
        env.close()
        out[name] = {
            pose: {
                "median": float(np.median([s for _, s in shares])),
                "max": float(max(s for _, s in shares)),
                "per_object_max": {
                    obj: max(s for o, s in shares if o == obj)
                    for obj in sorted({o for o, _ in shares})
                },
            }
            for pose, shares in rows.items()
        }
    return out


def main(argv: list[str] | None = None) -> dict:
    opts = parse(Options, argv, description=__doc__.split("\n\n")[0])
    result = {"options": {k: str(v) for k, v in vars(opts).items()}}
    result["sets"] = measure(opts)
    opts.out.mkdir(parents=True, exist_ok=True)
    (opts.out / "footprint.json").write_text(json.dumps(result, indent=2) + "\n")
    for name, poses in result["sets"].items():
        for pose, row in poses.items():
            print(
                f"{name:6s} {pose:9s} median {row['median']:.4f} max {row['max']:.4f}"
            )
    return result


if __name__ == "__main__":
    main()
