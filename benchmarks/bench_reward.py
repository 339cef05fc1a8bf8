"""Cost of the weak reward stack per env step (DownsampleGray [+ DownsampleColor] +
AnomalyDetection + FixationReward + VergencePenalty, both cameras), against the bare
env step.

    python benchmarks/bench_reward.py [--repeats 7] [--steps 200] [--threads 1]
        [--no-stacked] [--refine-steps 3] [--detector-input gray|rgb]
        [--center kde|blob] [--out FILE.json]

With ``--detector-input rgb`` the stack holds both downsamplings: the policy's gray
images and the colour detector's input.
Prints one JSON line: the stack's ms per step (median over repeats, transforms alone
on rendered observations), each stage's ms, the bare env step's ms and the ratio.
Uses the pretrained autoencoders of the cache (``python -m fixrl.pretrain``), or
randomly initialised ones of the same size with ``--random-weights`` (same cost).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch
from torchrl.envs import Compose

from fixrl.envs import StereoFixationEnv
from fixrl.models import TiedAutoencoder
from fixrl.pretrain import load_autoencoders, load_background
from fixrl.transforms import (
    AnomalyDetection,
    DownsampleColor,
    DownsampleGray,
    FixationReward,
    VergencePenalty,
)
from fixrl.transforms.anomaly import CENTERS, REFINE_STEPS
from fixrl.transforms.grayscale import CHANNELS, DETECTOR_INPUTS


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
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--random-weights", action="store_true")
    p.add_argument(
        "--no-stacked", action="store_true", help="one autoencoder call per camera"
    )
    p.add_argument(
        "--refine-steps", type=int, default=REFINE_STEPS, help="0: eq. 6 literally"
    )
    p.add_argument("--detector-input", choices=DETECTOR_INPUTS, default="gray")
    p.add_argument("--center", choices=CENTERS, default="kde")
    p.add_argument("--floor", action="store_true", help="the background floor")
    p.add_argument("--out", default="", help="also write the JSON line to this file")
    a = p.parse_args()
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
            stacked=not a.no_stacked,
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
            "stacked": not a.no_stacked,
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
