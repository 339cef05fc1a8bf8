"""``GymStereoFixationEnv``: the stereo head world as a gymnasium env (SII-B).

The same world as ``StereoFixationEnv`` (both are thin adapters around
``StereoHeadSim``), for users of other RL libraries, without a reward. The id
``fixrl/StereoFixation-v0``, registered at import of ``fixrl.envs``, makes
``fixrl.gym_task.StereoFixationTask``: the same spaces with the paper's rewards::

    import gymnasium, fixrl.envs
    env = gymnasium.make("fixrl/StereoFixation-v0", image_size=64)  # supervised

Observations (S of SII-B1): a ``Dict`` of ``pixels_left``/``pixels_right`` (uint8
H x W x 3) and ``joints`` (q, float32, 3). Action: Delta q (float32, 3), each
component in [-max_step_rad, max_step_rad]. Reward 0 (the task adds the reward).
Episodes end as *truncated* after ``max_steps`` = N_eps = 35 steps.

``info`` holds **privileged** ground truth (the policy must never read it): the exact
projections of the object's centre of gravity in the 200 x 200 frame, whether they
lie in the image, and ``fixation_error_px`` (e_p, eq. 11); and ``scene_version``, the
number of scheduled scene changes applied (``scene``/``scene_changes``, beyond the
paper: see ``fixrl.envs.scene_variation``).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any, Literal, get_args

import gymnasium
import numpy as np
from gymnasium import spaces

from fixrl.constants import EPISODE_STEPS, FULL_IMAGE_SIZE, MAX_STEP_RAD
from fixrl.envs.scene_variation import SceneChange, SceneConfig
from fixrl.envs.simulator import HeadConfig, StereoHeadSim

ActionScale = Literal["unit", "rad"]
ACTION_SCALES: tuple[str, ...] = get_args(ActionScale)

GYM_ID = "fixrl/StereoFixation-v0"
# a string entry point: fixrl.envs must not import the transforms (a layer above it)
GYM_ENTRY_POINT = "fixrl.gym_task:StereoFixationTask"


def check_action_scale(action_scale: str) -> None:
    if action_scale not in ACTION_SCALES:
        raise ValueError(
            f"action_scale must be one of {ACTION_SCALES}, got {action_scale!r}: "
            "'unit' for actions in [-1, 1] (SB3's convention), 'rad' for Delta q"
        )


def to_radians(action, sim: StereoHeadSim, action_scale: str) -> np.ndarray:
    """A gymnasium action as Delta q in radians: checked, then scaled by the step
    bound when the action box is [-1, 1]."""
    action = np.asarray(action, dtype=float)
    if action.shape != (3,) or not np.all(np.isfinite(action)):
        unit = "in [-1, 1]" if action_scale == "unit" else "Delta q, rad"
        raise ValueError(
            f"action must be 3 finite numbers ({unit}), got {action}: "
            "check the policy output"
        )
    if action_scale == "unit":
        action = action * sim.config.max_step_rad
    return action


def fixation_spaces(
    sim: StereoHeadSim, action_scale: str = "unit"
) -> tuple[spaces.Dict, spaces.Box]:
    """The observation space (S of SII-B1) and the action space of ``sim``: Delta q
    in [-1, 1] times the step bound (``"unit"``), or in radians (``"rad"``)."""
    s, bound = sim.config.image_size, sim.config.max_step_rad
    if action_scale == "unit":
        bound = 1.0
    observation = spaces.Dict(
        {
            "pixels_left": spaces.Box(0, 255, (s, s, 3), dtype=np.uint8),
            "pixels_right": spaces.Box(0, 255, (s, s, 3), dtype=np.uint8),
            "joints": spaces.Box(
                sim.joint_low.astype(np.float32),
                sim.joint_high.astype(np.float32),
                dtype=np.float32,
            ),
        }
    )
    return observation, spaces.Box(-bound, bound, (3,), dtype=np.float32)


class GymStereoFixationEnv(gymnasium.Env):
    """Binocular fixation of a random tabletop object by a 3-joint stereo head.

    Args:
        object_set: ``"train"``, ``"test"``, ``"all"`` or a path to a JSON set file.
        max_steps: N_eps, steps per episode (Table I: 35).
        image_size: side of the camera images (200 in the paper; small for tests).
        max_step_rad: bound of each action component (rad).
        action_scale: ``"unit"`` (default): actions in [-1, 1], scaled to
            ``max_step_rad`` (the convention of SB3 and most gymnasium learners);
            ``"rad"``: actions are Delta q in radians, in [-max_step_rad, max_step_rad].
        empty_table: no object (autoencoder pretraining, SII-C1a).
        render_mode: ``None`` or ``"rgb_array"`` (left and right views side by side).
        scene: the scene (``SceneConfig``; None: the paper's).
        scene_changes: ``SceneChange``s at env steps counted since construction.
        object_scales: beyond the paper, each object at each of these scales
            (``fixrl.envs.objects.at_scales``; (1.0,): the set as it is).

    Seed with ``reset(seed=...)``; the object choice and placement then come from
    gymnasium's ``np_random`` generator, the sensor noise from a child stream of the
    seed.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        object_set: str | Path = "train",
        *,
        max_steps: int = EPISODE_STEPS,
        image_size: int = FULL_IMAGE_SIZE,
        max_step_rad: float = MAX_STEP_RAD,
        action_scale: ActionScale = "unit",
        empty_table: bool = False,
        render_mode: str | None = None,
        scene: SceneConfig | None = None,
        scene_changes: Iterable[SceneChange] = (),
        object_scales: tuple[float, ...] = (1.0,),
    ):
        check_action_scale(action_scale)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.sim = StereoHeadSim(
            object_set,
            HeadConfig(
                max_steps=max_steps, image_size=image_size, max_step_rad=max_step_rad
            ),
            empty_table=empty_table,
            scene=scene,
            scene_changes=scene_changes,
            object_scales=object_scales,
        )
        self.config = self.sim.config
        self.sim.seed_noise(None)  # unseeded like np_random until reset(seed=...)
        self.action_scale = action_scale
        self.observation_space, self.action_space = fixation_spaces(
            self.sim, action_scale
        )
        self._t = 0
        self._frame: tuple[np.ndarray, np.ndarray] | None = None

    def _observation(self) -> dict[str, np.ndarray]:
        left, right = self.sim.render()
        self._frame = (left, right)
        return {
            "pixels_left": left,
            "pixels_right": right,
            "joints": self.sim.joints.astype(np.float32),
        }

    def _info(self) -> dict[str, Any]:
        """Privileged ground truth (never for the policy): projections and e_p."""
        uv_l, uv_r, in_view = self.sim.projections_px()
        return {
            "projection_left": uv_l,
            "projection_right": uv_r,
            "in_view_left": bool(in_view[0]),
            "in_view_right": bool(in_view[1]),
            "fixation_error_px": self.sim.fixation_error_px(),
            "scene_version": self.sim.scene_version,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Algorithm 1, lines 5-6: a new random object, then the head back to s_0."""
        super().reset(seed=seed)
        if seed is not None:
            self.sim.seed_noise(seed)
        self.sim.place_object(self.np_random)
        self.sim.set_joints(np.asarray(self.config.initial_joints, dtype=float))
        self._t = 0
        return self._observation(), self._info()

    def step(self, action):
        action = to_radians(action, self.sim, self.action_scale)
        self.sim.apply_action(action)
        self.sim.count_step()
        self._t += 1
        truncated = self._t >= self.config.max_steps
        return self._observation(), 0.0, False, truncated, self._info()

    def render(self) -> np.ndarray | None:
        """The last (left | right) views side by side (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        left, right = self._frame if self._frame is not None else self.sim.render()
        return np.concatenate([left, right], axis=1)

    def close(self) -> None:
        self.sim.close()
