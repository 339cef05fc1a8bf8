"""``StereoFixationTask``: the fixation task for gymnasium learners, with its rewards.

Registered at import of ``fixrl.envs`` as ``fixrl/StereoFixation-v0`` through a string
entry point (this module, and with it torch and the transforms, is imported on the
first ``gymnasium.make``)::

    import gymnasium, fixrl.envs
    env = gymnasium.make("fixrl/StereoFixation-v0", reward="supervised", image_size=64)
    vec = gymnasium.make_vec("fixrl/StereoFixation-v0", num_envs=2,
                             vectorization_mode="async", image_size=64)

One implementation of the rewards: the task steps the TorchRL ``StereoFixationEnv`` in
a ``TransformedEnv`` holding the transforms of ``fixrl.transforms`` and converts its
tensordicts to gymnasium's arrays, so a reward here is the number those transforms
give a TorchRL learner for the same state. ``reward=``:

- ``"supervised"`` (the default): eqs. 9-10 on the exact projections of the object's
  centre (``FixationReward.supervised()``) plus the vergence penalty of SIII-C
  (``VergencePenalty``), in [-2.5, 2].
- ``"weak"``: the paper's weakly supervised reward, eqs. 5-8 on the detections of the
  scene's pretrained background autoencoders (``AnomalyDetection``, pretrained on first
  use into the fixrl cache, as the learner recipe does), plus the vergence penalty.
  ``DetectionChange`` and ``GPOutlierFilter`` (SII-C3, the learner's ``filtered``
  settings) judge each transition; the decision is ``info["inlier"]``. The env cannot
  drop a transition itself (it has no say over what a gymnasium learner stores): a
  learner that follows Algorithm 1, line 3 skips storing the steps with
  ``info["inlier"] == False``.
- ``"none"``: reward 0, the bare world (as ``GymStereoFixationEnv``).

``scene=`` and ``scene_changes=`` (beyond the paper) are the TorchRL env's: a
``SceneConfig`` (or a dict of its fields) and ``SceneChange``s at env steps counted
since construction (``fixrl.envs.scene_variation``); ``info["scene_version"]`` is the
number of changes applied. The weak reward's autoencoders are those of the scene at
construction; a scheduled change is what they never saw.

Why supervised is the default: it is the task's reference reward, exact and ready at
once. The weak reward is the paper's point, but it costs a pretraining on first use
(minutes at 200 px) and is the paper's *noisy* case unless the learner applies the
filter's decision, so it is asked for by name.

Observations, actions and truncation are those of ``GymStereoFixationEnv``. ``info``
holds the privileged truth (projections, in-view flags, e_p of eq. 11; never for the
policy), each reward term (``reward_left``, ``reward_right``, ``reward_vergence``) and,
for the weak reward, the detections, Delta Det, ||Delta q||, ``inlier`` and
``gp_fitted``.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, Literal

import gymnasium
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import step_mdp

from fixrl import keys
from fixrl.constants import EPISODE_STEPS, FULL_IMAGE_SIZE, MAX_STEP_RAD
from fixrl.envs.gym_env import (
    ActionScale,
    check_action_scale,
    fixation_spaces,
    to_radians,
)
from fixrl.envs.scene_variation import SceneChange, SceneConfig, as_scene
from fixrl.envs.stereo_fixation import StereoFixationEnv
from fixrl.options import NonNegativeInt, PositiveInt, Range, check_value
from fixrl.pretrain import (
    load_background,
    load_or_pretrain_autoencoders,
)
from fixrl.pretrain.data import GRID
from fixrl.pretrain.occluders import MIN_OCCLUDER_SIZE, OCCLUDER_SIZE
from fixrl.transforms import GPOutlierFilter
from fixrl.transforms.gp_filter import N_GP
from fixrl.transforms.grayscale import DETECTOR_INPUTS
from fixrl.transforms.impulse_noise import ImpulseNoise
from fixrl.transforms.pipeline import RewardSpec, reward_transforms

REWARDS = ("supervised", "weak", "none")
PIXEL_KEYS = (keys.PIXELS_LEFT, keys.PIXELS_RIGHT)
# the learner recipe's 'filtered' case (recipes/ddpg_filtered.py defaults)
GP_LIKELIHOOD = "student_t"
# tensordict entries copied into info (privileged truth first)
INFO_KEYS = {
    "projection_left": keys.PROJECTION_LEFT,
    "projection_right": keys.PROJECTION_RIGHT,
    "in_view_left": keys.IN_VIEW_LEFT,
    "in_view_right": keys.IN_VIEW_RIGHT,
    "fixation_error_px": keys.FIXATION_ERROR_PX,
    "reward_left": keys.REWARD_LEFT,
    "reward_right": keys.REWARD_RIGHT,
    "reward_vergence": keys.REWARD_VERGENCE,
    "detection_left": keys.DETECTION_LEFT,
    "detection_right": keys.DETECTION_RIGHT,
    "detection_change_px": keys.DETECTION_CHANGE_PX,
    "joint_step_norm": keys.JOINT_STEP_NORM,
    "inlier": keys.INLIER,
    "scene_version": keys.SCENE_VERSION,
}


class StereoFixationTask(gymnasium.Env):
    """The fixation task with the reward of ``reward`` (see the module docstring).

    Args:
        object_set: ``"train"``, ``"test"``, ``"all"`` or a path to a JSON set file.
        reward: ``"supervised"`` (default), ``"weak"`` or ``"none"``.
        vergence_penalty: add the vergence term (SIII-C) to the fixation reward.
        reward_exponent: beyond the paper, p of each camera's r = 1 - 2 (d /
            d_max)^p (1: eqs. 7 / 9; below 1, steeper near fixation).
        max_steps, image_size, max_step_rad, action_scale: as
            ``GymStereoFixationEnv`` (actions in [-1, 1] by default; the TorchRL env
            behind it steps in radians).
        render_mode: ``None`` or ``"rgb_array"``.
        detector_input: what the weak reward's detector reads, ``"gray"`` (the
            paper's) or ``"rgb"``; forwarded to the autoencoders' loading.
        detector_center: ``"kde"`` (the paper's argmax, refined), ``"blob"`` or
            ``"silhouette"`` (``fixrl.transforms.centre``).
        detector_floor: detect above the empty scene's per-pose error (the cached
            ``BackgroundErrors`` of the scene's autoencoders). The recipe's default
            detector is ``detector_input="rgb", ae_occluders=0.5,
            detector_center="silhouette", detector_floor=True``; this env's default
            is the paper's.
        autoencoders: a (left, right) pair to use instead of the cached ones.
        cache: fixrl cache folder (default ``$FIXRL_CACHE`` or ``~/.cache/fixrl``).
        ae_grid, ae_epochs: pretraining grid side and epochs when the autoencoders
            must be pretrained first (``None``: the pretraining default).
        ae_occluders, ae_occluder_size: beyond the paper, read the denoising
            autoencoders pretrained with that share of occluded inputs and that
            largest occluder (the learner's options of the same names; 0: the
            paper's).
        gp_filter: judge transitions with the GP filter (weak reward only).
        n_gp: N_gp, transitions before the GP is fitted (Table I: 1000).
        filter_per_camera: regress each camera's Delta Det on its own joints' step
            (the learner's default); ``False``: the paper's ||Delta q||.
        gp_likelihood: ``"student_t"`` (the learner's default) or ``"gaussian"``.
        filter_two_step, detection, impulse_rate, impulse_run_length,
            reward_median_window: the learner's options of the same names (beyond
            the paper; ``fixrl.transforms.pipeline.RewardSpec``). The impulses'
            generator is reseeded by ``reset(seed=...)``.
        scene: the scene, a ``SceneConfig`` or a dict of its fields (None: the
            paper's).
        scene_changes: ``SceneChange``s (or (at_step, dict) pairs), sorted.
        object_scales: beyond the paper, each object at each of these scales, one
            drawn with the object per episode (``fixrl.envs.objects.at_scales``).

    Seed with ``reset(seed=...)``: gymnasium's ``np_random`` then drives the object
    choice and placement, and the seed (through a child stream) the sensor noise.
    The GP filter's state is per env (per vector worker).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        object_set: str | Path = "train",
        *,
        reward: str = "supervised",
        vergence_penalty: bool = True,
        reward_exponent: float = 1.0,
        max_steps: int = EPISODE_STEPS,
        image_size: int = FULL_IMAGE_SIZE,
        max_step_rad: float = MAX_STEP_RAD,
        action_scale: ActionScale = "unit",
        render_mode: str | None = None,
        detector_input: str = "gray",
        detector_center: str = "kde",
        detector_floor: bool = False,
        autoencoders=None,
        cache: str | Path | None = None,
        ae_grid: int = GRID,
        ae_epochs: int | None = None,
        ae_occluders: float = 0.0,
        ae_occluder_size: float = OCCLUDER_SIZE,
        gp_filter: bool = True,
        n_gp: int = N_GP,
        filter_per_camera: bool = True,
        gp_likelihood: str = GP_LIKELIHOOD,
        filter_two_step: bool = False,
        detection: str = "autoencoder",
        impulse_rate: float = 0.0,
        impulse_run_length: int = 1,
        reward_median_window: int = 0,
        scene: SceneConfig | dict | None = None,
        scene_changes: Iterable[SceneChange] = (),
        object_scales: tuple[float, ...] = (1.0,),
    ):
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        if detector_input not in DETECTOR_INPUTS:
            raise ValueError(
                f"detector_input must be one of {DETECTOR_INPUTS}, got "
                f"{detector_input!r}"
            )
        check_action_scale(action_scale)
        for name, value, hint in (
            ("max_steps", max_steps, PositiveInt),
            ("image_size", image_size, Annotated[int, Range(16)]),
            ("max_step_rad", max_step_rad, Annotated[float, Range(0, np.pi, True)]),
            ("ae_grid", ae_grid, Annotated[int, Range(2)]),
            ("ae_epochs", ae_epochs, PositiveInt | None),
            ("ae_occluders", ae_occluders, Annotated[float, Range(0, 1)]),
            (
                "ae_occluder_size",
                ae_occluder_size,
                Annotated[float, Range(MIN_OCCLUDER_SIZE, 1)],
            ),
            ("n_gp", n_gp, PositiveInt),
            ("detection", detection, Literal["autoencoder", "exact"]),
            ("impulse_rate", impulse_rate, Annotated[float, Range(0, 1, False, True)]),
            ("impulse_run_length", impulse_run_length, PositiveInt),
            ("reward_median_window", reward_median_window, NonNegativeInt),
            ("reward_exponent", reward_exponent, Annotated[float, Range(0, 1, True)]),
        ):
            check_value(name, value, hint)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.render_mode, self.reward = render_mode, reward
        base = StereoFixationEnv(
            object_set,
            max_steps=max_steps,
            image_size=image_size,
            max_step_rad=max_step_rad,
            scene=as_scene(scene),
            scene_changes=scene_changes,
            object_scales=tuple(object_scales),
        )
        self.sim, self.config = base.sim, base.config
        variant = dict(
            detector_input=detector_input,
            occluders=ae_occluders,
            occluder_size=ae_occluder_size,
        )
        if reward == "weak" and detection == "autoencoder" and autoencoders is None:
            autoencoders = load_or_pretrain_autoencoders(
                base.sim.scene_hash(),
                image_size,
                **variant,
                cache=cache,
                ae_grid=ae_grid,
                ae_epochs=ae_epochs,
                scene=base.sim.scene,
            )
        background = (
            load_background(base.sim.scene_hash(), cache, **variant)
            if reward == "weak" and detection == "autoencoder" and detector_floor
            else None
        )
        spec = RewardSpec(
            reward=reward,
            detection=detection,
            detector_input=detector_input,
            detector_center=detector_center,
            impulse_rate=impulse_rate,
            impulse_run_length=impulse_run_length,
            median_window=reward_median_window,
            vergence_penalty=vergence_penalty,
            reward_exponent=reward_exponent,
            filter_per_camera=filter_per_camera,
            filter_two_step=filter_two_step,
        )
        transforms = reward_transforms(
            spec, autoencoders=autoencoders, background=background
        )
        if reward == "weak" and gp_filter:  # Algorithm 1's filter, judged in the env
            transforms.append(
                GPOutlierFilter(
                    n_gp=n_gp, likelihood=gp_likelihood, two_step=filter_two_step
                )
            )
        self.torchrl_env = TransformedEnv(base, Compose(*transforms))
        """The TorchRL env and transforms behind this env (its reward is ours)."""
        self._gp = next((t for t in transforms if isinstance(t, GPOutlierFilter)), None)
        self._impulses = [t for t in transforms if isinstance(t, ImpulseNoise)]
        self.action_scale = action_scale
        self.observation_space, self.action_space = fixation_spaces(
            self.sim, action_scale
        )
        self._td: TensorDictBase | None = None
        self._seeded = False

    def _observation(self, td: TensorDictBase) -> dict[str, np.ndarray]:
        return {
            keys.PIXELS_LEFT: td.get(keys.PIXELS_LEFT).numpy(),
            keys.PIXELS_RIGHT: td.get(keys.PIXELS_RIGHT).numpy(),
            keys.JOINTS: td.get(keys.JOINTS).numpy(),
        }

    def _info(self, td: TensorDictBase) -> dict[str, Any]:
        """Privileged truth, the reward terms, and the weak reward's detections and
        filter decision: single values as Python scalars, vectors as arrays."""
        info: dict[str, Any] = {}
        for name, key in INFO_KEYS.items():
            value = td.get(key, None)
            if value is None:
                continue
            value = value.numpy()
            info[name] = value.reshape(-1)[0].item() if value.size == 1 else value
        if self._gp is not None:
            info["gp_fitted"] = bool(self._gp.fitted)
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Algorithm 1, lines 5-6: a new random object, then the head back to s_0."""
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            # gymnasium's generator is the env's: copy its state into the episodes'
            base = self.torchrl_env.base_env
            base.set_generator_state(self.np_random.bit_generator.state)
            if seed is not None:
                base.sim.seed_noise(int(seed))
            for noise in self._impulses:
                noise.generator.manual_seed(0 if seed is None else int(seed))
            self._seeded = True
        self._td = self.torchrl_env.reset()
        return self._observation(self._td), self._info(self._td)

    def step(self, action):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        action = to_radians(action, self.sim, self.action_scale)
        self._td.set(keys.ACTION, torch.from_numpy(action.astype(np.float32)))
        out = self.torchrl_env.step(self._td)
        nxt = out.get("next")
        # t+1 becomes the root: DetectionChange reads the detections at t there
        self._td = step_mdp(out)
        reward = float(nxt.get(keys.REWARD))  # 0 from the bare env for "none"
        truncated = bool(nxt.get("truncated"))
        return self._observation(nxt), reward, False, truncated, self._info(nxt)

    def render(self) -> np.ndarray | None:
        """The last (left | right) views side by side (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        if self._td is None:
            left, right = self.sim.render()
        else:
            left, right = (self._td.get(k).numpy() for k in PIXEL_KEYS)
        return np.concatenate([left, right], axis=1)

    def close(self) -> None:
        if not self.torchrl_env.is_closed:
            self.torchrl_env.close()
