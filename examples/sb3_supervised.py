"""An outside learner on the gymnasium task: Stable-Baselines3 SAC or TD3, supervised.

    pip install -e ".[sb3]"
    python examples/sb3_supervised.py           # SAC, 48 px, 10,000 steps, ~15 min
    python examples/sb3_supervised.py --algo td3 --steps 12000

Trains through ``gymnasium.make("fixrl/StereoFixation-v0", reward="supervised")``
only (what a new SB3 user writes: SB3's defaults but gamma, the batch and the buffer
size), then runs Algorithm 2's greedy episodes on the training and the test objects
and compares the final e_p (eq. 11) with a do-nothing policy (zero action: the head
stays at s_0) and a uniformly random one, on the same seeded placements. Writes one
JSON (default ``docs/results/sb3/<algo>_supervised.json``); docs/gymnasium.md.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import gymnasium
import numpy as np
import torch

import fixrl.envs  # noqa: F401  (registers fixrl/StereoFixation-v0)
from fixrl.cli import parse
from fixrl.envs import GYM_ID
from fixrl.evaluation.episodes import fixation_stats
from fixrl.options import (
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Range,
)


@dataclass(frozen=True)
class Options:
    """The command line of ``examples/sb3_supervised.py``."""

    algo: Literal["sac", "td3"] = "sac"
    """The SB3 learner."""
    steps: PositiveInt = 10_000
    """Env steps (= updates)."""
    image_size: Annotated[int, Range(36)] = 48
    """Camera image side, >= 36 (NatureCNN)."""
    learning_starts: NonNegativeInt = 1000
    """Env steps before the updates start."""
    batch_size: PositiveInt = 32
    """Transitions per update."""
    gamma: Annotated[float, Range(0, 1)] = 0.5
    """Discount factor (the recipe's gamma)."""
    lr: PositiveFloat = 3e-4
    """Adam learning rate, actor and critic."""
    noise_std: NonNegativeFloat = 0.02
    """TD3's Gaussian action noise, rad."""
    share_features: bool = False
    """One CNN for pi and Q (SB3's share_features_extractor)."""
    eval_episodes: PositiveInt = 50
    """Greedy episodes per object set."""
    seed: NonNegativeInt = 0
    """Seed of SB3 and of the random policy."""
    threads: PositiveInt = 1
    """torch threads."""
    out: str = ""
    """The JSON report ('': docs/results/sb3/<algo>_supervised.json)."""


def final_errors(env, act, n_episodes: int, seed: int) -> np.ndarray:
    """e_p at the end of ``n_episodes`` episodes from seeds seed, seed + 1, ..."""
    errors = np.empty(n_episodes)
    for i in range(n_episodes):
        obs, info = env.reset(seed=seed + i)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(act(obs))
            done = terminated or truncated
        errors[i] = info["fixation_error_px"]
    return errors


def make_model(algo: str, env, args):
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    common = dict(
        buffer_size=args.steps,
        learning_starts=args.learning_starts,
        batch_size=args.batch_size,
        gamma=args.gamma,
        learning_rate=args.lr,
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    # SB3's default: pi and Q each have their own CNN. With a shared one, SB3's SAC
    # trains it by pi's loss only and TD3 by both losses (the recipe's shared trunk is
    # trained by Q's alone): a TD3 run with it saturated (docs/gymnasium.md)
    shared = dict(policy_kwargs=dict(share_features_extractor=args.share_features))
    if algo == "td3":
        # SB3 adds the noise to the action scaled to [-1, 1]: rad / max_step_rad
        sigma = args.noise_std / env.unwrapped.config.max_step_rad
        noise = NormalActionNoise(np.zeros(3), np.full(3, sigma))
        return TD3("MultiInputPolicy", env, action_noise=noise, **shared, **common)
    if algo == "sac":
        return SAC("MultiInputPolicy", env, **shared, **common)
    raise ValueError(f"algo must be 'td3' or 'sac', got {algo!r}")


def main(argv: list[str] | None = None) -> dict:
    args = parse(Options, argv, description=__doc__)
    torch.set_num_threads(args.threads)
    out = Path(args.out or f"docs/results/sb3/{args.algo}_supervised.json")

    # the only fixrl line an SB3 user needs
    env = gymnasium.make(GYM_ID, reward="supervised", image_size=args.image_size)
    model = make_model(args.algo, env, args)
    start = time.time()
    model.learn(total_timesteps=args.steps)
    train_s = time.time() - start
    env.close()

    def greedy(obs):
        return model.predict(obs, deterministic=True)[0]

    zero = np.zeros(3, dtype=np.float32)
    results = {}
    for i, object_set in enumerate(("train", "test")):
        env = gymnasium.make(
            GYM_ID, object_set=object_set, reward="none", image_size=args.image_size
        )
        rng = np.random.default_rng(args.seed)
        seed = 100_000 * (i + 1)  # the same placements for every policy
        policies = {
            args.algo: greedy,
            "do_nothing": lambda obs: zero,
            "random": lambda obs, rng=rng: rng.uniform(-0.1, 0.1, 3).astype(np.float32),
        }
        results[object_set] = {
            name: fixation_stats(final_errors(env, act, args.eval_episodes, seed))
            for name, act in policies.items()
        }
        env.close()
    report = {
        "command": "python examples/sb3_supervised.py "
        + " ".join(argv or sys.argv[1:]),
        "algo": args.algo,
        "sb3": importlib.metadata.version("stable-baselines3"),
        "env": {"id": GYM_ID, "reward": "supervised", "image_size": args.image_size},
        "budget": {
            "env_steps": args.steps,
            "updates": args.steps - args.learning_starts,
            "learning_starts": args.learning_starts,
            "batch_size": args.batch_size,
            "gamma": args.gamma,
            "lr": args.lr,
            "noise_std": args.noise_std if args.algo == "td3" else None,
            "share_features_extractor": args.share_features,
        },
        "train_seconds": round(train_s, 1),
        "steps_per_s": round(args.steps / train_s, 2),
        "eval_episodes_per_set": args.eval_episodes,
        "final_e_p_px": results,
        "lower_than_do_nothing": {
            s: results[s][args.algo]["mean"] < results[s]["do_nothing"]["mean"]
            for s in results
        },
        "machine": f"{os.cpu_count()} CPU cores (shared), torch {torch.__version__}, "
        f"{platform.python_version()}, {args.threads} torch thread(s)",
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report))  # one JSON line, as the other benchmarks
    return report


if __name__ == "__main__":
    main()
