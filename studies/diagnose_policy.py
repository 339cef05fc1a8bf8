"""Why does a greedy policy stop short of the object? Diagnostics of its end states.

    python studies/diagnose_policy.py --checkpoint runs/x/checkpoint --episodes 16

Runs greedy episodes of N_eps steps (Algorithm 2) and, at each episode's end state s,
compares the policy's step pi(s) with the oracle's a* (the exact fixating joints minus
q, clipped to the action bound):

- ``stall_px``: how much e_p still changes over the last 10 steps (a still head);
- ``dq_segment``: Q(s, pi(s) + t (a* - pi(s))) - Q(s, pi(s)) for t = 0.25, 0.5, 1, with
  the critic in eval mode: positive values mean the critic prefers the fixating move
  and the actor does not follow it; negative ones, that the critic itself is wrong;
- ``cos_grad_eval`` / ``cos_grad_train``: cosine of dQ/da at pi(s) with a* - pi(s),
  with running (eval) and batch (train) BatchNorm statistics;
- ``bn_shift_rad``: |pi_train(s) - pi_eval(s)|, how far batch statistics move the
  action.

Prints a summary and writes ``diagnosis.json`` beside the checkpoint (or ``--out``).
Used for docs/learner.md ("Why the greedy policy stalled").
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from torchrl.envs import ExplorationType, set_exploration_type

from fixrl import keys  # noqa: E402
from fixrl.cli import parse
from fixrl.config.saved import load_learner_config
from fixrl.ddpg.agent import Agent
from fixrl.options import NonNegativeInt, Range
from fixrl.training.policy_file import load_policy
from fixrl.training.reward_env import build_env

SEGMENT = (0.25, 0.5, 1.0)


def cosine(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return (x * y).sum(-1) / (x.norm(dim=-1) * y.norm(dim=-1)).clamp_min(1e-12)


def end_states(agent: Agent, env, episodes: int):
    """Greedy episodes; their end states, a*, final e_p and stall."""
    states, stars, errors, stalls = [], [], [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for _ in range(episodes):
            rollout = env.rollout(
                agent.cfg.episode_steps, agent.actor, break_when_any_done=True
            )
            e_p = rollout.get(("next", *keys.FIXATION_ERROR_PX)).reshape(-1)
            last = rollout[-1]["next"].select(*agent.obs_keys).clone()
            q = last.get(keys.JOINTS).numpy()
            bound = agent.cfg.max_step_rad
            star = np.clip(env.base_env.oracle_joints() - q, -bound, bound)
            states.append(last)
            stars.append(torch.as_tensor(star, dtype=torch.float32))
            errors.append(float(e_p[-1]))
            stalls.append(float(e_p[-10:].max() - e_p[-10:].min()))
    return torch.stack(states), torch.stack(stars), errors, stalls


def critic_along(agent: Agent, states, actions) -> torch.Tensor:
    td = states.clone()
    td.set(keys.ACTION, actions)
    return agent.critic(td).get("state_action_value").reshape(-1)


def action_gradient(agent: Agent, states, actions) -> torch.Tensor:
    td = states.clone()
    a = actions.clone().requires_grad_(True)
    td.set(keys.ACTION, a)
    (grad,) = torch.autograd.grad(agent.critic(td).get("state_action_value").sum(), a)
    return grad


def diagnose(checkpoint: Path, config: Path, episodes: int, seed: int) -> dict:
    cfg = load_learner_config(config)
    env = build_env(cfg, object_set="train", seed=seed, training=False)
    agent = Agent(cfg, env.action_spec)
    load_policy(agent, checkpoint)
    agent.eval_mode()
    states, stars, errors, stalls = end_states(agent, env, episodes)
    env.close()
    with torch.no_grad():
        pi = agent.actor(states.clone()).get(keys.ACTION)
        q0 = critic_along(agent, states, pi)
        segment = [
            (critic_along(agent, states, pi + t * (stars - pi)) - q0).tolist()
            for t in SEGMENT
        ]
    cos_eval = cosine(action_gradient(agent, states, pi), stars - pi)
    # last: train-mode forwards update the BatchNorm running statistics
    agent.train_mode()  # batch statistics of these end states
    with torch.no_grad():
        pi_train = agent.actor(states.clone()).get(keys.ACTION)
    cos_train = cosine(action_gradient(agent, states, pi), stars - pi)
    agent.eval_mode()
    return {
        "checkpoint": str(checkpoint),
        "batch_norm": cfg.batch_norm,
        "shared_trunk": cfg.shared_trunk,
        "e_p": errors,
        "stall_px": stalls,
        "segment_t": list(SEGMENT),
        "dq_segment": [list(v) for v in zip(*segment, strict=True)],
        "cos_grad_eval": cos_eval.tolist(),
        "cos_grad_train": cos_train.tolist(),
        "bn_shift_rad": (pi_train - pi).norm(dim=-1).tolist(),
        "action_rad": pi.norm(dim=-1).tolist(),
    }


def summary(d: dict, near_px: float = 25.0) -> str:
    e = np.asarray(d["e_p"])
    near = e < near_px
    dq_end = np.asarray(d["dq_segment"])[:, -1]
    lines = [
        f"{d['checkpoint']}: batch_norm={d['batch_norm']} "
        f"shared_trunk={d['shared_trunk']}, {e.size} end states",
        f"final e_p mean / median {e.mean():.2f} / {np.median(e):.2f} px; "
        f"median stall over the last 10 steps {np.median(d['stall_px']):.2f} px",
        f"Q rises from pi(s) to a* (the critic prefers a*) for "
        f"{int((dq_end > 0)[near].sum())} of the {int(near.sum())} end states with "
        f"e_p < {near_px:g} px",
        f"dQ/da points away from a*: {int((np.asarray(d['cos_grad_eval']) < 0).sum())}"
        f" (eval mode), {int((np.asarray(d['cos_grad_train']) < 0).sum())} (train mode)"
        f" of {e.size}",
        f"mean |pi_train - pi_eval| {np.mean(d['bn_shift_rad']):.4f} rad, mean |pi| "
        f"{np.mean(d['action_rad']):.4f} rad",
    ]
    return "\n".join(lines)


@dataclass(frozen=True)
class Options:
    """The command line of ``studies/diagnose_policy.py``."""

    checkpoint: Path
    """A run's checkpoint folder."""
    config: Path | None = None
    """The run's config.json (None: the one beside the checkpoint folder)."""
    episodes: Annotated[int, Range(2)] = 16
    """Greedy episodes (>= 2: the batch statistics of cos_grad_train)."""
    seed: NonNegativeInt = 7
    """Seed of the evaluation env (its placements)."""
    out: Path | None = None
    """The diagnosis JSON (None: diagnosis.json beside the checkpoint folder)."""


def main() -> None:
    args = parse(Options, description=__doc__.splitlines()[0])
    torch.set_num_threads(1)
    config = args.config or args.checkpoint.parent / "config.json"
    if not config.exists():
        raise FileNotFoundError(f"no {config}: pass the run's --config")
    d = diagnose(args.checkpoint, config, args.episodes, args.seed)
    out = args.out or args.checkpoint.parent / "diagnosis.json"
    out.write_text(json.dumps(d, indent=1) + "\n")
    print(summary(d))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
