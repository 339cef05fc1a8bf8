"""The critic's Q landscape at a trained policy's fixed point (issue 24, item 1).

Is the residual 2-3 px of a trained policy the actor's or the critic's? Greedy
episodes run to their end on fixed seeded placements of each object set; at the
last state s (joints q) the study compares, for one more step:

- a_pi = pi(s), the policy's action;
- a_star, the exact fixation's joint delta (the geometric oracle, clipped to the
  action bound), which the critic never saw as such;
- a_Q = argmax_a Q(s, a), searched on a grid of actions around a_pi (a coarse grid
  of ``--grid`` points per joint over +-``--width`` rad, then a grid as fine again
  around its best point).

For each action, e_p after it is computed from the geometry (the joints set to
q + a, the object projected), as is the reward it would earn (eqs. 7-8 on the
exact projections, with the run's ``reward_exponent``). With the run's detector
(its pretrained autoencoders; not for a run that adapted them), the view after the
action is also rendered and detected, and the weak reward the learner would have
been given for it is recorded: a critic that agrees with the detected reward and
not with the exact one learned the detector's bias, not too little. Along the line from
a_pi through a_star, Q's best point t* (0: a_pi, 1: a_star) says whom the critic
agrees with. If e_p(a_Q) is about e_p(a_pi), the critic cannot tell better from
worse near fixation and the actor follows it; if e_p(a_Q) is far below, the critic
knows better and the actor does not find its maximum.

    python studies/q_landscape.py --checkpoint runs/x/checkpoint \
        [--episodes 50] [--out docs/results/precision/q_landscape.json]

Prints one JSON line with the headline figures.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from fixrl import keys
from fixrl.cli import parse
from fixrl.config.saved import load_learner_config
from fixrl.constants import FULL_IMAGE_SIZE
from fixrl.evaluation.episodes import episode_seeds
from fixrl.options import NON_EMPTY, PositiveFloat, Range
from fixrl.pretrain import load_detector
from fixrl.training.policy_file import agent_for
from fixrl.training.reward_env import build_env
from fixrl.transforms.grayscale import small_views
from fixrl.transforms.reward import fixation_reward

D_MAX = FULL_IMAGE_SIZE / math.sqrt(2)  # eq. 7's d_max, the half diagonal
LINE = np.linspace(-1.0, 2.0, 61)  # a_pi + t (a_star - a_pi)


def grid_actions(centre: np.ndarray, width: float, points: int) -> np.ndarray:
    """(points^3, 3) actions: ``centre`` + every combination of ``points`` offsets
    per joint over [-width, width]."""
    axis = np.linspace(-width, width, points)
    offsets = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1)
    return centre + offsets.reshape(-1, 3)


class Landscape:
    """Q(s, .) and the geometric e_p of one more step, at one state."""

    def __init__(self, critic, obs: dict, sim, bound: float, detector=None):
        self.critic, self.sim, self.bound = critic, sim, bound
        self.detector = detector
        self.q = np.asarray(sim.joints, dtype=float).copy()
        with torch.no_grad():
            left, right, joints = obs.values()
            self.features = critic.trunk(left[None], right[None])
            self.joints = joints.reshape(1, -1).float()

    def values(self, actions: np.ndarray) -> np.ndarray:
        """(N, 3) actions -> (N,) Q (the first head's), actions clipped as the env
        clips them."""
        a = torch.as_tensor(np.clip(actions, -self.bound, self.bound)).float()
        n = a.shape[0]
        with torch.no_grad():
            value = self.critic.value(
                self.features.expand(n, -1), self.joints.expand(n, -1), a
            )
        return value.reshape(-1).numpy()

    def errors(self, action: np.ndarray) -> tuple[float, list[float], list | None]:
        """e_p (eq. 11), the per-camera distances of the projection to the centre
        and (with a detector) of the detection, after one step of ``action``; the
        joints are put back after."""
        self.sim.apply_action(action)
        uv_l, uv_r, _ = self.sim.projections_px()
        detected = None if self.detector is None else self._detect()
        self.sim.set_joints(self.q)
        centre = FULL_IMAGE_SIZE / 2.0
        d = [float(np.linalg.norm(uv - centre)) for uv in (uv_l, uv_r)]
        if detected is not None:
            detected = [float(np.linalg.norm(uv - centre)) for uv in detected]
        return float(np.mean(d)), d, detected

    def _detect(self) -> list[np.ndarray]:
        """The detector's (u, v) per camera on the view at the current joints."""
        td = self.detector(small_views(*self.sim.render(), self.sim.joints))
        return [td[k].numpy() for k in (keys.DETECTION_LEFT, keys.DETECTION_RIGHT)]

    def best(self, centre: np.ndarray, width: float, points: int) -> np.ndarray:
        """argmax Q on a coarse grid around ``centre``, then on a grid as fine again
        around the coarse best point."""
        coarse = grid_actions(centre, width, points)
        top = coarse[self.values(coarse).argmax()]
        fine = grid_actions(top, 2 * width / (points - 1), points)
        return fine[self.values(fine).argmax()]


def reward_of(distances: list[float], exponent: float = 1.0) -> float:
    """Eqs. 7-8 summed over the cameras, from each camera's distance to the centre
    (``fixation_reward``, with the run's exponent)."""
    offsets = torch.tensor([[d, 0.0] for d in distances], dtype=torch.float64)
    zero = torch.zeros(2, dtype=torch.float64)
    return float(fixation_reward(offsets, zero, D_MAX, exponent).sum())


def state_row(agent, cfg, td, sim, width: float, points: int, detector=None) -> dict:
    """The comparison at one state (the last of an episode)."""
    obs = {k: td.get(k) for k in agent.obs_keys}
    with torch.no_grad():
        a_pi = agent.actor_net(*obs.values()).reshape(-1).double().numpy()
    land = Landscape(agent.critic_net, obs, sim, cfg.max_step_rad, detector)
    if not np.allclose(land.q, td.get(keys.JOINTS).double().numpy(), atol=1e-5):
        raise RuntimeError("the simulator is not at the rollout's last state")
    a_star = np.clip(sim.oracle_joints() - land.q, -land.bound, land.bound)
    a_q = land.best(a_pi, width, points)
    line = a_pi + LINE[:, None] * (a_star - a_pi)
    q_line = land.values(line)
    actions = {"pi": a_pi, "star": a_star, "q_max": a_q}
    row = {"e_p_now": float(sim.fixation_error_px())}
    values = land.values(np.stack(list(actions.values())))
    for (name, action), value in zip(actions.items(), values, strict=True):
        e_p, d, detected = land.errors(action)
        row[f"e_p_{name}"] = e_p
        row[f"reward_{name}"] = reward_of(d, cfg.reward_exponent)
        if detected is not None:
            row[f"detected_reward_{name}"] = reward_of(detected, cfg.reward_exponent)
        row[f"q_{name}"] = float(value)
    row["t_best_on_line"] = float(LINE[q_line.argmax()])
    row["q_range_on_line"] = float(q_line.max() - q_line.min())
    row["gap_star_pi_rad"] = float(np.abs(a_star - a_pi).max())
    return row


def run_detector(cfg, sim):
    """The run's detector on the evaluation scene, from its pretrained
    autoencoders; (None, why) where those are not what the run's reward used."""
    if cfg.reward == "supervised" or cfg.detection != "autoencoder":
        return None, "the run's reward reads no detector"
    if cfg.adapt_background:
        return None, "the run adapted its autoencoders; the pretrained ones differ"
    if cfg.scene_changes:
        return None, "the scene changed during the run"
    try:
        detector = load_detector(
            sim.scene_hash(),
            detector_input=cfg.detector_input,
            center=cfg.detector_center,
            floor=cfg.detector_floor,
        )
    except FileNotFoundError as missing:
        return None, str(missing).splitlines()[0]
    return detector, None


@torch.no_grad()
def rows_of(cfg, agent, object_set: str, n: int, width: float, points: int):
    env = build_env(cfg, object_set=object_set, seed=0, training=False)
    sim = env.base_env.sim
    detector, why = run_detector(cfg, sim)
    out = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for seed in episode_seeds(cfg.seed + 40_000, n):
            env.set_seed(int(seed), static_seed=True)
            rollout = env.rollout(cfg.episode_steps, agent.actor)
            last = rollout[-1].get("next")
            row = state_row(agent, cfg, last, sim, width, points, detector)
            row["object"] = sim.objects[sim.object_index].name
            out.append(row)
    env.close()
    return out, why


def summary(rows: list[dict]) -> dict:
    """Medians over the states, and how often the critic's argmax beats pi."""

    def med(key):
        return float(np.median([r[key] for r in rows]))

    keys_ = [k for k in rows[0] if k != "object"]
    out = {"states": len(rows), "median": {k: round(med(k), 4) for k in keys_}}
    better = [r["e_p_q_max"] < r["e_p_pi"] - 0.5 for r in rows]
    worse = [r["e_p_q_max"] > r["e_p_pi"] + 0.5 for r in rows]
    out["q_max_better_than_pi_by_0.5px"] = float(np.mean(better))
    out["q_max_worse_than_pi_by_0.5px"] = float(np.mean(worse))
    # does Q rank the exact fixation above pi's action, as the reward does?
    out["q_star_above_q_pi"] = float(np.mean([r["q_star"] > r["q_pi"] for r in rows]))
    out["reward_star_above_reward_pi"] = float(
        np.mean([r["reward_star"] > r["reward_pi"] for r in rows])
    )
    out["median_reward_gain_star_over_pi"] = round(
        float(np.median([r["reward_star"] - r["reward_pi"] for r in rows])), 4
    )
    out["median_q_gain_star_over_pi"] = round(
        float(np.median([r["q_star"] - r["q_pi"] for r in rows])), 4
    )
    if "detected_reward_pi" in rows[0]:
        gains = [r["detected_reward_star"] - r["detected_reward_pi"] for r in rows]
        out["detected_reward_star_above_pi"] = float(np.mean(np.array(gains) > 0))
        out["median_detected_reward_gain_star_over_pi"] = round(
            float(np.median(gains)), 4
        )
        # does Q order pi's action and its own argmax as the detected reward does?
        above = [r["detected_reward_q_max"] > r["detected_reward_pi"] for r in rows]
        out["detected_reward_q_max_above_pi"] = float(np.mean(above))
    return out


@dataclasses.dataclass(frozen=True)
class Options:
    """The command line of ``studies/q_landscape.py``."""

    checkpoint: Path
    """A run's checkpoint folder (its critic is needed: not a policy file)."""
    config: Path | None = None
    """The run's config.json (default: beside the checkpoint folder)."""
    episodes: Annotated[int, Range(1)] = 50
    """Greedy episodes per object set (fixed seeded placements)."""
    width: PositiveFloat = 0.03
    """Half-width (rad) of the coarse action grid around pi's action."""
    grid: Annotated[int, Range(3)] = 21
    """Grid points per joint (coarse and fine)."""
    sets: Annotated[tuple[str, ...], NON_EMPTY] = ("train", "test")
    """Object sets: 'train', 'test' or object-set JSON files."""
    out: Path = Path("docs/results/precision/q_landscape.json")
    """The JSON result."""


def main() -> None:
    a = parse(Options, description=__doc__.splitlines()[0])
    if not a.checkpoint.is_dir():
        raise SystemExit(
            f"--checkpoint {a.checkpoint} is not a run's checkpoint folder: the "
            "critic is only in checkpoints (policy files hold the actor)"
        )
    torch.set_num_threads(1)
    cfg = load_learner_config(a.config or a.checkpoint.parent / "config.json")
    cfg = dataclasses.replace(cfg, progress=False)
    agent = agent_for(a.checkpoint, cfg)
    result: dict = {
        "checkpoint": str(a.checkpoint),
        "width_rad": a.width,
        "grid": a.grid,
        "d_max_px": D_MAX,
        "sets": {},
    }
    for object_set in a.sets:
        rows, why = rows_of(cfg, agent, object_set, a.episodes, a.width, a.grid)
        result["sets"][object_set] = {**summary(rows), "rows": rows}
        if why is not None:
            result["sets"][object_set]["detected_skipped"] = why
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({s: v["median"] for s, v in result["sets"].items()}))


if __name__ == "__main__":
    main()
