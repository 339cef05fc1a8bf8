"""An outside learner on the gymnasium task: Stable-Baselines3 SAC or TD3, supervised.

    pip install -e ".[sb3]"
    python examples/sb3_supervised.py           # SAC, 48 px, 10,000 steps, ~15 min
    python examples/sb3_supervised.py --algo td3 --steps 12000
    python examples/sb3_supervised.py --fixrl s0=runs/sup_s0/checkpoint  # beside fixrl

Trains through ``gymnasium.make("fixrl/StereoFixation-v0", reward="supervised")``
only (what a new SB3 user writes: SB3's defaults but gamma, the batch and the buffer
size), then runs Algorithm 2's greedy episodes on the training and the test objects
and compares the final e_p (eq. 11) with a do-nothing policy (zero action: the head
stays at s_0) and a uniformly random one, on the same seeded placements. Writes one
JSON (default ``docs/results/sb3/<algo>_supervised.json``); docs/gymnasium.md.

``--fixrl NAME=CHECKPOINT``: fixrl policies (a run's checkpoint folder or a policy
file) run Algorithm 2 on the same placements, in fixrl's own env of their run
(``build_env``: the run's image size and policy input). Seeding that env with the
seed gymnasium's ``reset(seed=...)`` gets gives it the same object, placement and
sensor noise; the report checks it (``placements_match``: the do-nothing policy's
errors on the first 10 placements are equal in both envs).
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
from fixrl.evaluation.episodes import fixation_stats, run_test_episodes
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
    fixrl: tuple[str, ...] = ()
    """NAME=CHECKPOINT words: fixrl policies evaluated on the same placements."""
    skip_sb3: bool = False
    """Evaluate only the --fixrl policies and the baselines (no SB3 training)."""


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


class FixrlPolicy:
    """A fixrl checkpoint or policy file, run greedy in the env of its own run."""

    def __init__(self, word: str):
        from fixrl.config.saved import load_learner_config
        from fixrl.training.policy_file import agent_for

        name, sep, path = word.partition("=")
        if not sep or not name or not Path(path).exists():
            raise SystemExit(
                f"--fixrl {word!r} must be NAME=CHECKPOINT, an existing run's "
                "checkpoint folder or policy file"
            )
        self.name, self.path = name, Path(path)
        config = self.path.parent / "config.json"
        self.cfg = load_learner_config(config) if config.exists() else None
        self.agent = agent_for(self.path, self.cfg)
        self.cfg = self.agent.cfg

    def errors(self, object_set: str, seeds: list[int], act=None) -> np.ndarray:
        """Algorithm 2's e_p on the episodes of ``seeds``; ``act`` (a module)
        replaces the policy, e.g. a zero action for the placement check."""
        from fixrl.training.reward_env import build_env

        env = build_env(self.cfg, object_set=object_set, seed=0, training=False)
        policy = act if act is not None else self.agent.actor
        out = run_test_episodes(
            env, policy, len(seeds), self.cfg.episode_steps, progress=False, seeds=seeds
        )
        env.close()
        return out


def zero_policy():
    """A TensorDict module acting 0 rad on every joint (doing nothing)."""
    from tensordict.nn import TensorDictModule

    from fixrl import keys

    class Zero(torch.nn.Module):
        def forward(self, joints):
            return torch.zeros(*joints.shape[:-1], 3)

    return TensorDictModule(Zero(), in_keys=[keys.JOINTS], out_keys=[keys.ACTION])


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
    fixrl_policies = [FixrlPolicy(word) for word in args.fixrl]

    train_s = None
    if not args.skip_sb3:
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
    results, match, episodes = {}, {}, {}
    for i, object_set in enumerate(("train", "test")):
        env = gymnasium.make(
            GYM_ID, object_set=object_set, reward="none", image_size=args.image_size
        )
        rng = np.random.default_rng(args.seed)
        seed = 100_000 * (i + 1)  # the same placements for every policy
        box = env.action_space  # [-1, 1] per joint (the task's unit box)
        policies = {
            "do_nothing": lambda obs: zero,
            "random": lambda obs, rng=rng, box=box: rng.uniform(
                box.low, box.high
            ).astype(np.float32),
        }
        if not args.skip_sb3:
            policies = {args.algo: greedy, **policies}
        errors = {
            name: final_errors(env, act, args.eval_episodes, seed)
            for name, act in policies.items()
        }
        env.close()
        seeds = list(range(seed, seed + args.eval_episodes))
        for policy in fixrl_policies:
            # the placement check on the first episodes (a do-nothing episode costs
            # as much as the policy's)
            k = min(len(seeds), 10)
            still = policy.errors(object_set, seeds[:k], zero_policy())
            match[f"{policy.name}/{object_set}"] = bool(
                np.allclose(still, errors["do_nothing"][:k], atol=1e-3)
            )
            errors[f"fixrl_{policy.name}"] = policy.errors(object_set, seeds)
        results[object_set] = {name: fixation_stats(e) for name, e in errors.items()}
        episodes[object_set] = {
            n: [round(float(x), 4) for x in e] for n, e in errors.items()
        }
    report = {
        "command": "python examples/sb3_supervised.py "
        + " ".join(argv or sys.argv[1:]),
        "algo": args.algo,
        "sb3": None
        if args.skip_sb3
        else importlib.metadata.version("stable-baselines3"),
        "env": {"id": GYM_ID, "reward": "supervised", "image_size": args.image_size},
        "budget": None
        if args.skip_sb3
        else {
            "env_steps": args.steps,
            "updates": args.steps - args.learning_starts,
            "learning_starts": args.learning_starts,
            "batch_size": args.batch_size,
            "gamma": args.gamma,
            "lr": args.lr,
            "noise_std": args.noise_std if args.algo == "td3" else None,
            "share_features_extractor": args.share_features,
        },
        "train_seconds": None if train_s is None else round(train_s, 1),
        "steps_per_s": None if train_s is None else round(args.steps / train_s, 2),
        "fixrl": {
            p.name: {
                "checkpoint": str(p.path),
                "reward": p.cfg.reward,
                "total_steps": p.cfg.total_steps,
                "episode_steps": p.cfg.episode_steps,
                "seed": p.cfg.seed,
            }
            for p in fixrl_policies
        },
        "placements_match": match,
        "eval_episodes_per_set": args.eval_episodes,
        "final_e_p_px": results,
        "lower_than_do_nothing": {
            s: {
                name: stats["mean"] < results[s]["do_nothing"]["mean"]
                for name, stats in results[s].items()
                if name not in ("do_nothing", "random")
            }
            for s in results
        },
        "machine": f"{os.cpu_count()} CPU cores (shared), torch {torch.__version__}, "
        f"{platform.python_version()}, {args.threads} torch thread(s)",
        "errors_px": episodes,  # each episode's final e_p, in seed order
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report))  # one JSON line, as the other benchmarks
    return report


if __name__ == "__main__":
    main()
