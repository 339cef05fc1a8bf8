"""One DDPG update of the default learner: its time in fp32 and under bf16 autocast.

Issue 24 asks that the default train no slower than the 0.2.0 learner; the batch of
32 doubled the update (``bench_train.py --baseline-root``). This times the update
alone, on a batch of real transitions (a rollout of the default's training env under
its exploration policy), in the recipe's fp32 and under ``torch.autocast("cpu",
bfloat16)``, alternating, ``--repeats`` blocks of ``--updates`` updates each, and
gives the paired median ratio. It also runs one update of each from the same
weights and batch and reports how far bf16's losses and updated weights are from
fp32's: a first look at the numerics, not the study a default would need.

    python benchmarks/bench_update.py [--repeats 8] [--updates 30] \
        [--out docs/results/bench_update.json]
"""

from __future__ import annotations

import copy
import json
import os
import platform
import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from fixrl import keys
from fixrl.cli import parse
from fixrl.config.learner import learner_config
from fixrl.ddpg.agent import Agent
from fixrl.ddpg.replay import stored_keys
from fixrl.options import PositiveInt
from fixrl.training.reward_env import build_env


@dataclass(frozen=True)
class Options:
    """The command line of ``benchmarks/bench_update.py``."""

    repeats: PositiveInt = 8
    """Blocks of each variant, alternating (medians and paired ratios)."""
    updates: PositiveInt = 30
    """Timed updates per block (after 5 untimed ones)."""
    out: str = ""
    """Write the JSON result here too ('': print only)."""


def precision(name: str):
    """The context of one variant: fp32 as the recipe runs, or bf16 autocast."""
    if name == "bf16":
        return torch.autocast("cpu", dtype=torch.bfloat16)
    return nullcontext()


def real_batch(cfg, agent: Agent):
    """``cfg.batch_size`` stored transitions of the default's training env."""
    env = build_env(cfg, object_set="train", seed=0, training=True)
    with torch.no_grad():
        rollout = env.rollout(
            max(64, cfg.batch_size), agent.explore, break_when_any_done=False
        )
    env.close()
    rollout.set(("next", keys.INLIER), torch.ones(*rollout.shape, 1, dtype=torch.bool))
    stored = rollout.select(*stored_keys(cfg.policy_input), strict=False)
    return stored[: cfg.batch_size].clone()


def update_ms(agent: Agent, batch, name: str, updates: int) -> float:
    with precision(name):
        for _ in range(5):
            agent.update(batch)
        start = time.perf_counter()
        for _ in range(updates):
            agent.update(batch)
    return 1e3 * (time.perf_counter() - start) / updates


def numerics(agent: Agent, batch) -> dict:
    """One update of each variant from the same weights: their losses and the
    largest relative change of a weight between them."""
    out, weights = {}, {}
    for name in ("fp32", "bf16"):
        twin = copy.deepcopy(agent)
        with precision(name):
            out[name] = twin.update(batch)
        weights[name] = {
            k: v.detach().clone() for k, v in twin.critic_net.state_dict().items()
        }
    worst = max(
        float((weights["bf16"][k] - v).abs().max() / v.abs().max().clamp(min=1e-12))
        for k, v in weights["fp32"].items()
        if v.is_floating_point()
    )
    return {"losses": out, "critic_weights_max_rel_diff": worst}


def main() -> None:
    a = parse(Options, description=__doc__.splitlines()[0])
    cfg = learner_config()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(0)
    probe = build_env(cfg, object_set="train", seed=0, training=False)
    agent = Agent(cfg, probe.action_spec)
    probe.close()
    batch = real_batch(cfg, agent)
    agent.train_mode()
    check = numerics(agent, batch)
    times: dict[str, list[float]] = {"fp32": [], "bf16": []}
    for i in range(a.repeats):
        order = ("fp32", "bf16") if i % 2 == 0 else ("bf16", "fp32")
        for name in order:
            times[name].append(update_ms(agent, batch, name, a.updates))
    ratios = [b / f for f, b in zip(times["fp32"], times["bf16"], strict=True)]
    result = {
        "batch_size": cfg.batch_size,
        "policy_input": cfg.policy_input,
        "median_update_ms": {k: float(np.median(v)) for k, v in times.items()},
        "paired_ratio_bf16_vs_fp32": float(np.median(ratios)),
        "ratios": ratios,
        "update_ms": times,
        "numerics": check,
        "repeats": a.repeats,
        "updates": a.updates,
        "threads": cfg.threads,
        "cores": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
        "torch": torch.__version__,
    }
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(result, indent=2) + "\n")
    print(
        json.dumps(
            {
                k: result[k]
                for k in ("median_update_ms", "paired_ratio_bf16_vs_fp32", "numerics")
            }
        )
    )


if __name__ == "__main__":
    main()
