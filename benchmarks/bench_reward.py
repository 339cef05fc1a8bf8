"""Cost of the weak reward stack per env step (DownsampleGray [+ DownsampleColor] +
AnomalyDetection + FixationReward + VergencePenalty, both cameras), against the bare
env step.

    python benchmarks/bench_reward.py [--repeats 7] [--steps 200] [--threads 1]
        [--stacked false] [--refine-steps 3] [--detector-input gray|rgb]
        [--center kde|blob] [--out FILE.json]

With ``--detector-input rgb`` the stack holds both downsamplings: the policy's gray
images and the colour detector's input.
Prints one JSON line: the stack's ms per step (median over repeats, transforms alone
on rendered observations), each stage's ms, the bare env step's ms and the ratio.
Uses the pretrained autoencoders of the cache (``python -m fixrl.pretrain``), or
randomly initialised ones of the same size with ``--random-weights`` (same cost).
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from torchrl.envs import Compose

from fixrl.cli import parse
from fixrl.envs import StereoFixationEnv
from fixrl.models import TiedAutoencoder
from fixrl.options import NonNegativeInt, PositiveInt
from fixrl.pretrain import load_autoencoders, load_background
from fixrl.transforms import (
    AnomalyDetection,
    DownsampleColor,
    DownsampleGray,
    FixationReward,
    VergencePenalty,
)
from fixrl.transforms.anomaly import REFINE_STEPS, DetectorCenter
from fixrl.transforms.grayscale import CHANNELS, DetectorInput


@dataclass(frozen=True)
class Options:
    """The command line of ``benchmarks/bench_reward.py``."""

    repeats: PositiveInt = 7
    """Repeats of each measurement (median)."""
    steps: PositiveInt = 200
    """Transformed observations per repeat."""
    threads: PositiveInt = 1
    """torch threads."""
    random_weights: bool = False
    """Randomly initialised autoencoders of the same size (same cost)."""
    stacked: bool = True
    """Both cameras in one autoencoder call (false: one call per camera)."""
    refine_steps: NonNegativeInt = REFINE_STEPS
    """Mean-shift steps after the argmax (0: eq. 6 literally)."""
    detector_input: DetectorInput = "gray"
    """What the detector reads: 'gray' or 'rgb'."""
    center: DetectorCenter = "kde"
    """The detection: 'kde' (the refined argmax) or 'blob' (the blob's centroid)."""
    floor: bool = False
    """Detect above the background floor."""
    out: str = ""
    """Also write the JSON line to this file ('': none)."""


def _median_ms(fn, steps: int, repeats: int) -> float:
    """Median over ``repeats`` of the mean ms of ``steps`` calls of ``fn(i)``."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for i in range(steps):
            fn(i)
        times.append((time.perf_counter() - start) / steps * 1e3)
    return statistics.median(times)


def main() -> None:
    a = parse(Options, description=__doc__)
    torch.set_num_threads(a.threads)
    env = StereoFixationEnv("train", seed=0)
    channels = CHANNELS[a.detector_input]
    aes = (
        [TiedAutoencoder(channels=channels), TiedAutoencoder(channels=channels)]
        if a.random_weights
        else load_autoencoders(env.sim.scene_hash(), detector_input=a.detector_input)
    )
    colour = [DownsampleColor()] if a.detector_input == "rgb" else []
    stages = [
        DownsampleGray(),
        *colour,
        AnomalyDetection(
            aes,
            stacked=a.stacked,
            refine_steps=a.refine_steps,
            center=a.center,
            background=load_background(
                env.sim.scene_hash(), detector_input=a.detector_input
            )
            if a.floor
            else None,
        ),
        FixationReward(),
        VergencePenalty(),
    ]
    stack = Compose(*stages)
    # a pool of real observations (an object in view, random joints) to transform
    td = env.reset()
    pool = []
    for _ in range(32):
        td = env.rand_step(td)
        pool.append(td["next"].exclude("reward", "done", "terminated", "truncated"))
        td = td["next"]
    one = lambda i: stack._call(pool[i % len(pool)].clone(False))  # noqa: E731
    one(0)
    stack_ms = _median_ms(one, a.steps, a.repeats)
    stage_ms = {}
    work = [p.clone(False) for p in pool]
    for stage in stages:
        stage_ms[type(stage).__name__] = _median_ms(
            lambda i, s=stage: s._call(work[i % len(work)]), a.steps, a.repeats
        )  # noqa: B023
    td = env.reset()

    def bare(i):
        nonlocal td
        td = env.rand_step(td)["next"]
        if i % 35 == 34:
            td = env.reset()

    bare_ms = _median_ms(bare, a.steps, a.repeats)
    line = json.dumps(
        {
            "bench": "reward_stack",
            "detector_input": a.detector_input,
            "center": a.center,
            "floor": a.floor,
            "stack_ms_per_step": round(stack_ms, 4),
            "stage_ms": {k: round(v, 4) for k, v in stage_ms.items()},
            "bare_env_step_ms": round(bare_ms, 4),
            "ratio_to_env_step": round(stack_ms / bare_ms, 4),
            "threads": a.threads,
            "repeats": a.repeats,
            "steps": a.steps,
            "random_weights": a.random_weights,
            "stacked": a.stacked,
            "refine_steps": a.refine_steps,
        }
    )
    print(line)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(line + "\n")
    env.close()


if __name__ == "__main__":
    main()
