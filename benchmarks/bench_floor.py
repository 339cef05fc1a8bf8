"""Cost of the background floor's lookup per env step: both cameras in one batched
``BackgroundErrors.floors`` call against one ``floor`` call per camera, side by side.

    python benchmarks/bench_floor.py [--repeats 21] [--steps 500] [--threads 1]
        [--detector-input rgb] [--out FILE.json]

The two ways alternate within one process (repeat by repeat, the order switched
every repeat), so that a host whose speed drifts slows both alike. Each call looks up
the floor at one joint vector q (batch [], the env-step path), drawn at random over
the pretraining grid. Prints one JSON line: each way's median ms per step, the ratio
of the medians and the median of the per-repeat ratios; both give the same floors
(checked on every joint vector before timing). Uses the floor of the cache
(``python -m fixrl.pretrain``).
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from fixrl.cli import parse
from fixrl.envs import StereoFixationEnv
from fixrl.options import PositiveInt
from fixrl.pretrain import load_background
from fixrl.transforms.grayscale import DetectorInput


@dataclass(frozen=True)
class Options:
    """The command line of ``benchmarks/bench_floor.py``."""

    repeats: PositiveInt = 21
    """Repeats of each way (medians)."""
    steps: PositiveInt = 500
    """Lookups per repeat."""
    threads: PositiveInt = 1
    """torch threads."""
    detector_input: DetectorInput = "rgb"
    """Whose floor: the 'gray' or the 'rgb' autoencoders'."""
    out: str = ""
    """Also write the JSON line to this file ('': none)."""


def main() -> None:
    a = parse(Options, description=__doc__)
    torch.set_num_threads(a.threads)
    env = StereoFixationEnv("train", seed=0)
    floor = load_background(env.sim.scene_hash(), detector_input=a.detector_input)
    env.close()
    low = torch.stack([floor.pan_0[0], floor.pan_1[0], floor.tilt[0]])
    high = torch.stack([floor.pan_0[-1], floor.pan_1[-1], floor.tilt[-1]])
    generator = torch.Generator().manual_seed(0)
    joints = low + torch.rand(a.steps, 3, generator=generator) * (high - low)

    def per_camera(q):
        return torch.stack([floor.floor(c, q[c], q[2]) for c in range(2)])

    for q in joints:
        if not torch.equal(floor.floors(q), per_camera(q)):
            raise AssertionError(f"floors and floor differ at q = {q.tolist()}")
    ways = {"per_camera": per_camera, "batched": floor.floors}
    times: dict[str, list[float]] = {name: [] for name in ways}
    for r in range(a.repeats):
        order = list(ways) if r % 2 == 0 else list(ways)[::-1]
        for name in order:
            start = time.perf_counter()
            for q in joints:
                ways[name](q)
            times[name].append((time.perf_counter() - start) / a.steps * 1e3)
    medians = {name: statistics.median(t) for name, t in times.items()}
    ratios = [b / p for b, p in zip(times["batched"], times["per_camera"], strict=True)]
    line = json.dumps(
        {
            "bench": "floor_lookup",
            "detector_input": a.detector_input,
            "ms_per_step": {k: round(v, 4) for k, v in medians.items()},
            "ratio_of_medians": round(medians["batched"] / medians["per_camera"], 4),
            "median_paired_ratio": round(statistics.median(ratios), 4),
            "threads": a.threads,
            "repeats": a.repeats,
            "steps": a.steps,
        }
    )
    print(line)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(line + "\n")


if __name__ == "__main__":
    main()
