"""Algorithm 2's time, serial against parallel workers, measured side by side.

    python benchmarks/bench_eval.py [--episodes 100] [--workers 2] [--repeats 3]
        [--checkpoint runs/x/checkpoint] [--out docs/results/bench_eval.json]

Runs ``evaluate_policy`` (the recipe's evaluation) on the train and test sets with
the default 200 x 200 configuration, once in this process and once split among
``--workers`` processes, alternating, ``--repeats`` times; reports the medians,
their ratio, the extrapolation to 2 x 2000 episodes, and whether the errors of the
two agree episode by episode (they must: each episode has its own seed).
"""

from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch

from fixrl.cli import parse
from fixrl.config.learner import learner_config
from fixrl.ddpg.agent import Agent
from fixrl.evaluation.parallel import evaluate_policy
from fixrl.options import PositiveInt, Range
from fixrl.training.policy_file import (
    load_policy,
    policy_settings_of,
    with_policy_settings,
)
from fixrl.training.reward_env import build_env


@dataclass(frozen=True)
class Options:
    """The command line of ``benchmarks/bench_eval.py``."""

    episodes: PositiveInt = 100
    """Episodes per object set."""
    workers: Annotated[int, Range(2)] = os.cpu_count() or 2
    """Worker processes of the parallel evaluation (default: the CPU cores)."""
    repeats: PositiveInt = 3
    """Serial and parallel evaluations, alternating (medians)."""
    checkpoint: str = ""
    """A run's checkpoint folder or policy file ('': the untrained policy)."""
    out: str = "docs/results/bench_eval.json"
    """The JSON result."""


def main() -> None:
    a = parse(Options, description=__doc__.splitlines()[0])
    torch.set_num_threads(1)
    cfg = learner_config(eval_episodes=a.episodes, progress=False)
    if a.checkpoint:  # the policy's own network settings
        cfg = with_policy_settings(cfg, policy_settings_of(Path(a.checkpoint)))
    env = build_env(cfg, object_set="train", seed=0, training=False)
    agent = Agent(cfg, env.action_spec)
    env.close()
    if a.checkpoint:
        load_policy(agent, Path(a.checkpoint))
    agent.eval_mode()
    sets = ("train", "test")
    times: dict[str, list[float]] = {"serial": [], "parallel": []}
    same = True
    for _ in range(a.repeats):
        out = {}
        for mode, workers in (("serial", 1), ("parallel", a.workers)):
            t = time.perf_counter()
            out[mode] = evaluate_policy(cfg, agent.actor, sets, workers=workers)
            times[mode].append(time.perf_counter() - t)
        same &= all(
            np.array_equal(out["serial"][s][0], out["parallel"][s][0]) for s in sets
        )
    med = {k: float(np.median(v)) for k, v in times.items()}
    steps = 2 * a.episodes * cfg.episode_steps
    result = {
        "episodes_per_set": a.episodes,
        "workers": a.workers,
        "repeats": a.repeats,
        "seconds": times,
        "median_seconds": med,
        "speedup": med["serial"] / med["parallel"],
        "ms_per_step_serial": 1000 * med["serial"] / steps,
        "minutes_for_2x2000": {k: v * 2000 / a.episodes / 60 for k, v in med.items()},
        "same_errors": bool(same),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores",
        "checkpoint": a.checkpoint or "(untrained policy)",
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
