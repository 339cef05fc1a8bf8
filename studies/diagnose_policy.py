"""Why does a greedy policy stop short of the object? Diagnostics of its end states.

    python studies/diagnose_policy.py --checkpoint runs/x/checkpoint --episodes 16 \
        [--object-set eval --objects coral_small_sphere]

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
  action;
- ``detection_offset_px`` / ``detection_error_px``: the mean over the cameras of the
  detection's distance P_O^c - (100, 100) to the image centre, and of its distance to
  the object's projection P_pr^c (None where the env has no detector). A policy that
  centres its detection has a small offset; a detector that misses at the end state
  has a large error. With ``--object-set eval --objects NAME`` this tells the policy's
  failure on an unseen object from the detector's.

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
from fixrl.constants import FULL_IMAGE_SIZE
from fixrl.ddpg.agent import Agent
from fixrl.options import NonNegativeInt, Range
from fixrl.training.policy_file import load_policy
from fixrl.training.reward_env import build_env

SEGMENT = (0.25, 0.5, 1.0)
MAX_TRIES_PER_EPISODE = 200  # placements drawn per episode asked, at most (--objects)


def cosine(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return (x * y).sum(-1) / (x.norm(dim=-1) * y.norm(dim=-1)).clamp_min(1e-12)


def end_states(agent: Agent, env, episodes: int, objects: tuple[str, ...] = ()):
    """Greedy episodes (only those whose object is in ``objects``, if given); their
    end states, a*, final e_p, stall, object names and the end state's detection."""
    states, stars, errors, stalls, names, detections = [], [], [], [], [], []
    sim = env.base_env.sim
    tries = 0
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        while len(states) < episodes:
            tries += 1
            if tries > MAX_TRIES_PER_EPISODE * episodes:
                raise ValueError(
                    f"{len(states)} of {episodes} episodes had an object of {objects} "
                    f"after {tries - 1} placements: check --objects against the "
                    "--object-set's objects"
                )
            start = env.reset()
            name = sim.objects[sim.object_index].name
            if objects and name not in objects:
                continue
            rollout = env.rollout(
                agent.cfg.episode_steps,
                agent.actor,
                tensordict=start,
                auto_reset=False,
                break_when_any_done=True,
            )
            e_p = rollout.get(("next", *keys.FIXATION_ERROR_PX)).reshape(-1)
            end = rollout[-1]["next"]
            last = end.select(*agent.obs_keys).clone()
            q = last.get(keys.JOINTS).numpy()
            bound = agent.cfg.max_step_rad
            star = np.clip(env.base_env.oracle_joints() - q, -bound, bound)
            states.append(last)
            stars.append(torch.as_tensor(star, dtype=torch.float32))
            errors.append(float(e_p[-1]))
            stalls.append(float(e_p[-10:].max() - e_p[-10:].min()))
            names.append(name)
            detections.append(detection_at_end(end, sim))
    return torch.stack(states), torch.stack(stars), errors, stalls, names, detections


def detection_at_end(end, sim) -> tuple[float, float] | None:
    """(mean over the cameras of |P_O^c - image centre|, of |P_O^c - P_pr^c|) at an
    end state, in the 200 x 200 frame; None without a detector."""
    found = [end.get(k, None) for k in (keys.DETECTION_LEFT, keys.DETECTION_RIGHT)]
    if any(d is None for d in found):
        return None
    centre = np.full(2, FULL_IMAGE_SIZE / 2)
    projections = sim.projections_px()[:2]
    offset = np.mean([np.linalg.norm(d.numpy() - centre) for d in found])
    error = np.mean(
        [np.linalg.norm(d.numpy() - p) for d, p in zip(found, projections, strict=True)]
    )
    return float(offset), float(error)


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


def diagnose(
    checkpoint: Path,
    config: Path,
    episodes: int,
    seed: int,
    object_set: str = "train",
    objects: tuple[str, ...] = (),
) -> dict:
    cfg = load_learner_config(config)
    env = build_env(cfg, object_set=object_set, seed=seed, training=False)
    known = {o.name for o in env.base_env.sim.objects}
    unknown = sorted(set(objects) - known)
    if unknown:
        env.close()
        raise ValueError(
            f"--objects {unknown} are not in the {object_set!r} set; its objects: "
            f"{sorted(known)}"
        )
    agent = Agent(cfg, env.action_spec)
    load_policy(agent, checkpoint)
    agent.eval_mode()
    states, stars, errors, stalls, names, detections = end_states(
        agent, env, episodes, objects
    )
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
        "object_set": object_set,
        "objects": names,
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
        "detection_offset_px": [None if d is None else d[0] for d in detections],
        "detection_error_px": [None if d is None else d[1] for d in detections],
        "per_object": per_object(names, errors, stalls, detections),
    }


def per_object(names, errors, stalls, detections) -> dict:
    """Per object: its end states' count and the medians of e_p, the stall and (with
    a detector) the detection's offset from the centre and error."""
    out = {}
    for name in sorted(set(names)):
        mine = [i for i, n in enumerate(names) if n == name]
        found = [detections[i] for i in mine if detections[i] is not None]
        out[name] = {
            "end_states": len(mine),
            "e_p_median_px": float(np.median([errors[i] for i in mine])),
            "stall_median_px": float(np.median([stalls[i] for i in mine])),
            "detection_offset_median_px": (
                float(np.median([d[0] for d in found])) if found else None
            ),
            "detection_error_median_px": (
                float(np.median([d[1] for d in found])) if found else None
            ),
        }
    return out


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
    offsets = [v for v in d["detection_offset_px"] if v is not None]
    if offsets:
        errors = [v for v in d["detection_error_px"] if v is not None]
        lines.append(
            f"at the end states, the detection is a median {np.median(offsets):.2f} px "
            f"from the image centre and {np.median(errors):.2f} px from the object's "
            "projection"
        )
    if len(d["per_object"]) > 1:
        lines.append("per object (medians, px): e_p, stall, detection offset, error")
        for name, row in d["per_object"].items():
            cells = [
                row[k]
                for k in (
                    "e_p_median_px",
                    "stall_median_px",
                    "detection_offset_median_px",
                    "detection_error_median_px",
                )
            ]
            text = ", ".join("-" if v is None else f"{v:.2f}" for v in cells)
            lines.append(f"  {name} ({row['end_states']}): {text}")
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
    object_set: str = "train"
    """The objects of the episodes: 'train', 'test' or 'eval'."""
    objects: tuple[str, ...] = ()
    """Only episodes with these objects of the set (placements of others are
    skipped); (): every object."""
    out: Path | None = None
    """The diagnosis JSON (None: diagnosis.json beside the checkpoint folder)."""


def main() -> None:
    args = parse(Options, description=__doc__.splitlines()[0])
    torch.set_num_threads(1)
    config = args.config or args.checkpoint.parent / "config.json"
    if not config.exists():
        raise FileNotFoundError(f"no {config}: pass the run's --config")
    d = diagnose(
        args.checkpoint,
        config,
        args.episodes,
        args.seed,
        args.object_set,
        args.objects,
    )
    out = args.out or args.checkpoint.parent / "diagnosis.json"
    out.write_text(json.dumps(d, indent=1) + "\n")
    print(summary(d))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
