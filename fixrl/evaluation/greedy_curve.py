"""Greedy evaluation during training: the learning curve of the policy itself.

The per-step e_p of ``fixation_error.csv`` is the error under exploration noise. As
SB3's ``EvalCallback`` does, ``GreedyCurve`` runs, every ``cfg.greedy_eval_every``
steps and at the last one, ``cfg.greedy_eval_episodes`` greedy episodes (Algorithm 2)
on fixed seeded placements of the training objects: the same episodes each time, so
the curve moves only with the policy. Its rows go to the run's metric scalars (CSV
and wandb: ``greedy_fixation_error_px``, its median, and the seconds spent), which a
resume cuts back to the checkpoint like every other log.

It leaves training untouched: its env has its own seeded generator and the global
Python, NumPy and torch streams are saved before and restored after, so a
synchronous run gives the same weights and logs with or without it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tensordict.nn import TensorDictModuleBase

from fixrl.config.learner import LearnerConfig
from fixrl.config.scene_options import parse_scene, parse_scene_changes, scene_at
from fixrl.evaluation.episodes import episode_seeds, run_test_episodes
from fixrl.training.checkpoint import rng_state, set_rng_state
from fixrl.training.learning_curve import read_scalar_csv
from fixrl.training.logs import GREEDY_KEY
from fixrl.training.reward_env import build_env, load_detector_state
from fixrl.training.run_folder import RunFolder

GREEDY_SEED_OFFSET = 30_000
"""Placements from ``cfg.seed + GREEDY_SEED_OFFSET``: neither training's episodes nor
Algorithm 2's (``EVAL_SEED_OFFSET``) nor the video's."""
STAY_BELOW_PX = 5.0
"""The learning-speed threshold: steps until the greedy e_p stays at or below it."""


class GreedyCurve:
    """Greedy episodes on fixed placements, due every ``cfg.greedy_eval_every``."""

    def __init__(self, cfg: LearnerConfig):
        self.cfg = cfg
        self.seeds = episode_seeds(
            cfg.seed + GREEDY_SEED_OFFSET, cfg.greedy_eval_episodes
        )
        self.env = None  # built on first use, kept for the run

    def due(self, step: int, n: int) -> bool:
        """Whether the batch of ``n`` steps that ended at ``step`` crossed a multiple
        of the period, or reached the last step."""
        every = self.cfg.greedy_eval_every
        return bool(every) and (step % every < n or step >= self.cfg.total_steps)

    def __call__(
        self,
        actor: TensorDictModuleBase,
        step: int | None = None,
        detector: dict | None = None,
    ) -> dict[str, float]:
        """The greedy e_p of ``actor`` on the fixed episodes (mean, median, seconds),
        in the scene of training step ``step`` (None: after its last change), with
        the training env's ``detector`` when it changes during the run
        (``detector_state``; None: the pretrained one)."""
        saved, start = rng_state(), time.perf_counter()
        scene = self._scene(step)
        if self.env is not None and self.env.base_env.sim.scene != scene:
            self.close()  # the scene changed since the last evaluation
        if self.env is None:
            self.env = build_env(
                self.cfg, object_set="train", seed=0, training=False, scene_step=step
            )
        if detector is not None:
            load_detector_state(self.env, detector)
        errors = run_test_episodes(
            self.env,
            actor,
            len(self.seeds),
            self.cfg.episode_steps,
            progress=False,
            seeds=self.seeds,
        )
        set_rng_state(saved)
        return {
            GREEDY_KEY: float(np.mean(errors)),
            "greedy_fixation_error_median_px": float(np.median(errors)),
            "greedy_eval_s": time.perf_counter() - start,
        }

    def _scene(self, step: int | None):
        start = parse_scene(self.cfg.scene)
        return scene_at(start, parse_scene_changes(self.cfg.scene_changes), step)

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None


def read_greedy_curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(steps, mean greedy e_p) of a run; empty arrays when it logged none."""
    return read_scalar_csv(RunFolder(run_dir).scalar(GREEDY_KEY))


def steps_until_stays_below(
    steps: np.ndarray, values: np.ndarray, threshold: float = STAY_BELOW_PX
) -> int | None:
    """The first logged step from which every logged value is <= ``threshold``
    (None: the curve ends above it, or there is none)."""
    above = np.nonzero(np.asarray(values) > threshold)[0]
    first = 0 if above.size == 0 else above[-1] + 1
    return int(steps[first]) if first < len(steps) else None
