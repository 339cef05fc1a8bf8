"""``StereoFixationEnv``: the stereo head world as a TorchRL ``EnvBase`` (SII-B).

Observations ``pixels_left``/``pixels_right`` (uint8 H x W x 3) and ``joints`` (q);
action Delta q bounded by ``max_step_rad``; episodes of ``max_steps`` = N_eps = 35
steps end as *truncated*. The env itself is reward-free (reward 0): the reward case
of an experiment is a choice of transforms (``fixrl.transforms``). Privileged ground
truth is written under the ``"truth"`` prefix (see ``fixrl.keys``).

Scene variation (beyond the paper): ``scene=`` a ``SceneConfig`` (lights, table,
clutter, sensor noise) and ``scene_changes=`` ``SceneChange``s applied when the env's
step counter (steps since construction, across episodes) reaches their ``at_step``.
Every output carries ``("scene", "version")``, the number of changes applied. A
resumed run restores ``episode_rng_state`` with ``set_generator_state`` and
``episode_scene_state`` with ``set_scene_state`` (the step counter, the version and
the sensor noise's generator at the current episode's reset), then resets.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from fixrl import keys
from fixrl.constants import EPISODE_STEPS, MAX_STEP_RAD
from fixrl.envs.scene_variation import SceneChange, SceneConfig
from fixrl.envs.simulator import (
    FULL_IMAGE_SIZE,
    HeadConfig,
    StereoHeadSim,
    fixation_error,
)


class StereoFixationEnv(EnvBase):
    """Binocular fixation of a random tabletop object by a 3-joint stereo head.

    Args:
        object_set: ``"train"``, ``"test"``, ``"all"`` or a path to a JSON set file.
        seed: seed of the env's own generator (object choice and placement) and,
            through a child stream, of the sensor noise.
        max_steps: N_eps, steps per episode (Table I: 35).
        image_size: side of the camera images (200 in the paper; small for tests).
        max_step_rad: bound of each action component (rad).
        empty_table: no object (autoencoder pretraining, SII-C1a).
        scene: the scene (``SceneConfig``; None: the paper's).
        scene_changes: ``SceneChange``s, sorted by ``at_step``.
        object_scales: beyond the paper, each object of the set at each of these
            scales, one drawn with the object (``fixrl.envs.objects.at_scales``).
        device: torch device of the output tensors.
    """

    batch_locked = True

    def __init__(
        self,
        object_set: str | Path = "train",
        *,
        seed: int | None = None,
        max_steps: int = EPISODE_STEPS,
        image_size: int = FULL_IMAGE_SIZE,
        max_step_rad: float = MAX_STEP_RAD,
        empty_table: bool = False,
        scene: SceneConfig | None = None,
        scene_changes: Iterable[SceneChange] = (),
        object_scales: tuple[float, ...] = (1.0,),
        device: str | torch.device = "cpu",
    ):
        super().__init__(device=device, batch_size=torch.Size([]))
        self.config = HeadConfig(
            max_steps=max_steps, image_size=image_size, max_step_rad=max_step_rad
        )
        self.sim = StereoHeadSim(
            object_set,
            self.config,
            empty_table=empty_table,
            scene=scene,
            scene_changes=scene_changes,
            object_scales=object_scales,
        )
        self._rng = np.random.default_rng(seed)
        self.sim.seed_noise(seed)
        self.episode_scene_state = self.sim.scene_state()
        self._t = 0
        self._make_specs()

    # -- specs --------------------------------------------------------------------
    def _make_specs(self) -> None:
        s, dev = self.config.image_size, self.device
        pixels = Bounded(0, 255, (s, s, 3), dtype=torch.uint8, device=dev)
        low = torch.as_tensor(self.sim.joint_low, dtype=torch.float32)
        high = torch.as_tensor(self.sim.joint_high, dtype=torch.float32)
        uv = Unbounded((2,), dtype=torch.float32, device=dev)
        flag = Categorical(2, (1,), dtype=torch.bool, device=dev)
        truth = Composite(
            projection_left=uv,
            projection_right=uv.clone(),
            in_view_left=flag,
            in_view_right=flag.clone(),
            fixation_error_px=Unbounded((1,), device=dev),
            device=dev,
        )
        self.observation_spec = Composite(
            {
                keys.PIXELS_LEFT: pixels,
                keys.PIXELS_RIGHT: pixels.clone(),
                keys.JOINTS: Bounded(low, high, (3,), dtype=torch.float32, device=dev),
                keys.TRUTH: truth,
                keys.SCENE: Composite(
                    version=Unbounded((1,), dtype=torch.int64, device=dev), device=dev
                ),
            },
            device=dev,
        )
        bound = self.config.max_step_rad
        self.action_spec = Bounded(-bound, bound, (3,), dtype=torch.float32, device=dev)
        self.reward_spec = Unbounded((1,), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            done=flag.clone(),
            terminated=flag.clone(),
            truncated=flag.clone(),
            device=dev,
        )

    # -- named task quantities -----------------------------------------------------
    def fixation_error_px(self) -> float:
        """e_p (eq. 11) of the current state, 200 x 200 frame."""
        return self.sim.fixation_error_px()

    def object_to_center_px(self) -> np.ndarray:
        """Per camera, ||P_pr^c - P_I^c|| in the 200 x 200 frame."""
        uv_l, uv_r, _ = self.sim.projections_px()
        centre = FULL_IMAGE_SIZE / 2
        return np.array([np.linalg.norm(uv_l - centre), np.linalg.norm(uv_r - centre)])

    def set_joints(self, q) -> np.ndarray:
        """Move the head to q (clamped); used for the pretraining grid."""
        return self.sim.set_joints(np.asarray(q, dtype=float))

    def oracle_joints(self) -> np.ndarray:
        """Exact fixation configuration of the current object (the e_p floor)."""
        return self.sim.oracle_joints()

    # -- EnvBase ----------------------------------------------------------------------
    def _observation(self, truncated: bool) -> TensorDict:
        """Observation, privileged truth and done flags, built in one go on the env's
        device: ``EnvBase.step`` copies a device-less TensorDict with ``.to(device)``
        (a measurable share of a step) and each later ``set`` is validated again."""
        left, right = self.sim.render()
        uv_l, uv_r, in_view = self.sim.projections_px()
        dev, f32 = self.device, torch.float32
        flag = torch.tensor([truncated], device=dev)
        return TensorDict(
            {
                keys.PIXELS_LEFT: torch.from_numpy(left).to(dev),
                keys.PIXELS_RIGHT: torch.from_numpy(right).to(dev),
                keys.JOINTS: torch.as_tensor(self.sim.joints, dtype=f32, device=dev),
                keys.TRUTH: {
                    "projection_left": torch.as_tensor(uv_l, dtype=f32, device=dev),
                    "projection_right": torch.as_tensor(uv_r, dtype=f32, device=dev),
                    "in_view_left": torch.as_tensor(in_view[:1], device=dev),
                    "in_view_right": torch.as_tensor(in_view[1:], device=dev),
                    "fixation_error_px": torch.tensor(
                        [fixation_error(uv_l, uv_r)], dtype=f32, device=dev
                    ),
                },
                keys.SCENE: {
                    "version": torch.tensor(
                        [self.sim.scene_version], dtype=torch.int64, device=dev
                    )
                },
                "done": flag,
                "truncated": flag.clone(),
                "terminated": torch.zeros(1, dtype=torch.bool, device=dev),
            },
            batch_size=self.batch_size,
            device=dev,
        )

    def _reset(
        self, tensordict: TensorDictBase | None = None, **kwargs
    ) -> TensorDictBase:
        # Algorithm 1, lines 5-6: a new random object, then back to s_0
        self.episode_rng_state = copy.deepcopy(self._rng.bit_generator.state)
        self.episode_scene_state = self.sim.scene_state()
        self.sim.place_object(self._rng)
        self.sim.set_joints(np.asarray(self.config.initial_joints, dtype=float))
        self._t = 0
        return self._observation(truncated=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(keys.ACTION).detach().cpu().double().numpy().reshape(-1)
        if not np.all(np.isfinite(action)):
            raise ValueError(
                f"action must be finite, got {action}: check the policy "
                "output (the env does not clamp NaN or inf)"
            )
        self.sim.apply_action(action)
        self.sim.count_step()  # a change due at this step shows in its observation
        self._t += 1
        out = self._observation(truncated=self._t >= self.config.max_steps)
        # the env is reward-free: the reward case is a choice of transforms
        out.set(keys.REWARD, torch.zeros(1, dtype=torch.float32, device=self.device))
        return out

    def set_generator_state(self, state: dict) -> None:
        """Restore the env's generator, e.g. to ``episode_rng_state`` (the state before
        the current episode's reset) so that the next reset replays that episode's
        object and placement: how a resumed run continues exactly where it stopped."""
        self._rng.bit_generator.state = copy.deepcopy(state)

    def scene_state(self) -> dict:
        """The scene's checkpointable state now: env steps counted, scene version
        (changes applied) and the sensor noise's generator state. The generator of
        the placements is ``set_generator_state``'s, kept apart."""
        return self.sim.scene_state()

    def start_scene_at(self, step: int) -> None:
        """Count the scene's steps from ``step`` (the scene due then is shown): an
        env made for a run resumed at that step, whose noise is freshly seeded."""
        self.sim.set_scene_state(
            {**self.sim.scene_state(), **self.sim.schedule.state_at(step)}
        )

    def set_scene_state(self, state: dict) -> None:
        """Restore a ``scene_state()``, e.g. ``episode_scene_state`` (the state at the
        current episode's reset): with ``set_generator_state(episode_rng_state)``,
        the next reset replays that episode, scene and noise included, and the
        scheduled changes come at the same steps."""
        self.sim.set_scene_state(state)

    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)
        self.sim.seed_noise(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.sim.close()
        super().close(raise_if_closed=raise_if_closed)
