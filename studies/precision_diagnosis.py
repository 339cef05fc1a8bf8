"""Where does a trained policy's residual fixation error come from?

Runs greedy episodes of ``--steps`` steps (default 2 x N_eps, longer than training's)
on fixed seeded placements of each object set and, per camera and per object, splits
the final image offset of the object's projection from the image centre (eq. 11's
P_pr - P_I, 200 x 200 frame) into a systematic part (its mean over episodes) and a
scatter (its standard deviation), and records how the error evolves over an episode
and how far the policy still moves the joints at its fixed point.

    python studies/precision_diagnosis.py --checkpoint runs/x/checkpoint \
        [--episodes 100] [--steps 70] [--out docs/results/precision/<name>.json]

Prints one JSON line with the headline figures.
"""

from __future__ import annotations

import dataclasses
import json
from collections import defaultdict
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from fixrl import keys
from fixrl.cli import parse
from fixrl.config.saved import load_learner_config
from fixrl.constants import FULL_IMAGE_SIZE
from fixrl.evaluation.episodes import episode_seeds
from fixrl.options import NON_EMPTY, Range
from fixrl.training.policy_file import agent_for
from fixrl.training.reward_env import build_env

CENTRE = FULL_IMAGE_SIZE / 2.0
CHECK_STEPS = (5, 35, 70)  # e_p at these steps of an episode


@torch.no_grad()
def episodes(cfg, actor: TensorDictModuleBase, object_set: str, n: int, steps: int):
    """Per episode: the object, e_p at every step, the final (u, v) offsets of each
    camera and the mean |Delta q| over the last 10 steps."""
    env = build_env(cfg, object_set=object_set, seed=0, training=False)
    sim = env.base_env.sim
    out = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for seed in episode_seeds(cfg.seed + 40_000, n):
            env.set_seed(int(seed), static_seed=True)
            rollout = env.rollout(steps, actor, break_when_any_done=False)
            nxt = rollout.get("next")
            e_p = nxt.get(keys.FIXATION_ERROR_PX).reshape(-1).numpy()
            offsets = [
                (nxt.get(k)[-1].numpy() - CENTRE).tolist()
                for k in (keys.PROJECTION_LEFT, keys.PROJECTION_RIGHT)
            ]
            moves = rollout.get(keys.ACTION)[-10:].abs().mean().item()
            name = sim.objects[sim.object_index].name
            out.append({"object": name, "e_p": e_p, "offset": offsets, "move": moves})
    env.close()
    return out


def split(rows: list[dict]) -> dict:
    """Systematic offset and scatter per camera, over the given episodes."""
    uv = np.asarray([r["offset"] for r in rows])  # (episodes, camera, 2)
    bias, scatter = uv.mean(0), uv.std(0)
    final = np.asarray([r["e_p"][-1] for r in rows])
    return {
        "episodes": len(rows),
        "mean_e_p": float(final.mean()),
        "bias_px": {
            c: bias[i].round(3).tolist() for i, c in enumerate(("left", "right"))
        },
        "scatter_px": {
            c: scatter[i].round(3).tolist() for i, c in enumerate(("left", "right"))
        },
        # |mean offset| per camera, against the mean |offset|: the systematic share
        "bias_share": float(
            np.linalg.norm(bias, axis=-1).mean()
            / np.linalg.norm(uv, axis=-1).mean().clip(1e-9)
        ),
    }


@dataclasses.dataclass(frozen=True)
class Options:
    """The command line of ``studies/precision_diagnosis.py``."""

    checkpoint: Path
    """A run's checkpoint folder."""
    config: Path | None = None
    """The run's config.json (None: the one beside the checkpoint folder)."""
    episodes: Annotated[int, Range(2)] = 100
    """Greedy episodes per object set (>= 2: a scatter)."""
    steps: Annotated[int, Range(max(CHECK_STEPS))] = 70
    """Steps per episode (at least the last step of CHECK_STEPS)."""
    sets: Annotated[tuple[str, ...], NON_EMPTY] = ("train", "test")
    """Object sets: 'train', 'test' or object-set JSON files."""
    out: Path = Path("docs/results/precision/diagnosis.json")
    """The JSON result."""


def main() -> None:
    a = parse(Options, description=__doc__.splitlines()[0])
    torch.set_num_threads(1)
    cfg = load_learner_config(a.config or a.checkpoint.parent / "config.json")
    # episodes as long as asked (the env truncates at episode_steps)
    cfg = dataclasses.replace(cfg, episode_steps=a.steps, progress=False)
    agent = agent_for(a.checkpoint, cfg)
    result: dict = {"checkpoint": str(a.checkpoint), "steps": a.steps, "sets": {}}
    for object_set in a.sets:
        rows = episodes(cfg, agent.actor, object_set, a.episodes, a.steps)
        e_p = np.stack([r["e_p"] for r in rows])
        by_object = defaultdict(list)
        for r in rows:
            by_object[r["object"]].append(r)
        result["sets"][object_set] = {
            **split(rows),
            "mean_e_p_at_step": {t: float(e_p[:, t - 1].mean()) for t in CHECK_STEPS},
            "mean_move_last10_rad": float(np.mean([r["move"] for r in rows])),
            "per_object": {
                name: split(group) for name, group in sorted(by_object.items())
            },
        }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1) + "\n")
    headline = {
        s: {k: v[k] for k in ("mean_e_p", "bias_share", "mean_e_p_at_step")}
        for s, v in result["sets"].items()
    }
    print(json.dumps(headline))


if __name__ == "__main__":
    main()
