"""The one builder of a reward case's transforms (SIII-C), for every env that has one.

``reward_transforms(spec, ...)`` turns a ``RewardSpec`` into the ordered list that the
learner's env (``fixrl.training.reward_env.build_env``) and the gymnasium task
(``fixrl.gym_task``) both put in their ``Compose``, so that a reward case means the
same numbers in both:

- weak: the detector's small images -> ``AnomalyDetection`` (eqs. 5-6), or the exact
  projection (``detection="exact"``); ``ImpulseNoise`` when impulses are asked for;
  eqs. 7-8 (``FixationReward``);
- supervised: eqs. 9-10 (``FixationReward.supervised()``);
- then the optional median of each camera's reward, the vergence penalty and, for the
  weak reward, ``DetectionChange`` (the GP filter's input).

The GP filter itself is not in the list: the learner runs it on collected batches,
the gymnasium task appends it to its env.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from torchrl.envs import Transform

from fixrl import keys
from fixrl.constants import GRAY_SIZE
from fixrl.transforms.anomaly import AnomalyDetection, DetectorCenter
from fixrl.transforms.detection_change import CAMERA_JOINTS, DetectionChange
from fixrl.transforms.grayscale import DownsampleColor, DownsampleGray
from fixrl.transforms.impulse_noise import ImpulseNoise
from fixrl.transforms.reward import FixationReward, VergencePenalty
from fixrl.transforms.reward_median import RewardMedianFilter


@dataclass(frozen=True)
class RewardSpec:
    """What a reward case is made of; defaults: the paper's weak reward."""

    reward: Literal["weak", "supervised", "none"] = "weak"
    detection: Literal["autoencoder", "exact"] = "autoencoder"
    """The weak reward's P_O: the autoencoders' detection, or the true projection."""
    detector_input: Literal["gray", "rgb"] = "gray"
    detector_center: DetectorCenter = "kde"
    impulse_rate: float = 0.0
    """Per camera, the share of steps whose detection is an impulse (0: none)."""
    impulse_run_length: int = 1
    median_window: int = 0
    """Median of each camera's reward over the last k steps (0: off)."""
    vergence_penalty: bool = True
    reward_exponent: float = 1.0
    """p of eqs. 7 / 9 as r = 1 - 2 (d / d_max)^p (beyond the paper; 1: eq. 7)."""
    filter_per_camera: bool = True
    """``DetectionChange`` per camera on its own joints (False: the paper's ||Dq||)."""
    filter_two_step: bool = False
    raw_error_maps: bool = False
    """Also write the detector's error maps before the floor (``RAW_ERROR_MAP_*``),
    for the adaptive background model."""
    error_maps: bool = False
    """Also write the detector's error maps above the floor (``ERROR_MAP_*``), for
    pi's anomaly input (``ErrorMapImages``)."""

    @property
    def weak(self) -> bool:
        return self.reward == "weak"

    @property
    def needs_autoencoders(self) -> bool:
        return self.weak and self.detection == "autoencoder"

    def detector(
        self, autoencoders, *, background=None, gray_present: bool = False
    ) -> list[Transform]:
        """``detector_transforms`` with this spec's input and centre estimate."""
        return detector_transforms(
            autoencoders,
            self.detector_input,
            center=self.detector_center,
            background=background,
            gray_present=gray_present,
            raw_error_maps=self.raw_error_maps,
            error_maps=self.error_maps,
        )


def detector_transforms(
    autoencoders,
    detector_input: str = "gray",
    *,
    center: str = "kde",
    background=None,
    gray_present: bool = False,
    raw_error_maps: bool = False,
    error_maps: bool = False,
) -> list[Transform]:
    """The detector's small images and the detection (eqs. 5-6). ``gray_present``:
    the env already makes the 50 x 50 gray images (the policy's), which a gray
    detector of that size reads as they are. ``raw_error_maps``: also write the
    error maps before the background floor (``RAW_ERROR_MAP_LEFT/RIGHT``);
    ``error_maps``: the maps above it (``ERROR_MAP_LEFT/RIGHT``)."""
    size = autoencoders[0].config.image_size
    if detector_input == "rgb":
        small = [DownsampleColor(size=size)]
    elif gray_present and size == GRAY_SIZE:
        small = []
    else:
        small = [DownsampleGray(size=size)]
    in_keys = (
        (keys.COLOR_LEFT, keys.COLOR_RIGHT)
        if detector_input == "rgb"
        else (keys.GRAY_LEFT, keys.GRAY_RIGHT)
    )
    raw = (
        (keys.RAW_ERROR_MAP_LEFT, keys.RAW_ERROR_MAP_RIGHT) if raw_error_maps else None
    )
    detect = AnomalyDetection(
        autoencoders,
        in_keys=in_keys,
        center=center,
        background=background,
        raw_error_map_keys=raw,
        error_map_keys=(
            (keys.ERROR_MAP_LEFT, keys.ERROR_MAP_RIGHT) if error_maps else None
        ),
    )
    return [*small, detect]


def reward_transforms(
    spec: RewardSpec,
    *,
    autoencoders=None,
    background=None,
    seed: int = 0,
    gray_present: bool = False,
) -> list[Transform]:
    """The transforms of ``spec``, in order (see the module docstring)."""
    if spec.reward == "none":
        return []
    transforms: list[Transform] = []
    if spec.weak:
        if spec.needs_autoencoders:
            if autoencoders is None:
                raise ValueError(
                    "the weak reward with detection='autoencoder' needs the scene's "
                    "pretrained autoencoders (python -m fixrl.pretrain)"
                )
            transforms += spec.detector(
                autoencoders, background=background, gray_present=gray_present
            )
        if spec.detection == "exact" or spec.impulse_rate > 0:
            # beyond the paper: impulses at a known rate on the exact (or detected) P_O
            source = (
                (keys.PROJECTION_LEFT, keys.PROJECTION_RIGHT)
                if spec.detection == "exact"
                else (keys.DETECTION_LEFT, keys.DETECTION_RIGHT)
            )
            transforms.append(
                ImpulseNoise(
                    rate=spec.impulse_rate,
                    run_length=spec.impulse_run_length,
                    in_keys=source,
                    seed=seed,
                )
            )
        transforms.append(FixationReward(exponent=spec.reward_exponent))
    else:
        transforms.append(FixationReward.supervised(exponent=spec.reward_exponent))
    if spec.median_window:  # beyond the paper (after ref. [11])
        transforms.append(RewardMedianFilter(window=spec.median_window))
    if spec.vergence_penalty:
        transforms.append(VergencePenalty())
    if spec.weak:
        per_camera = CAMERA_JOINTS if spec.filter_per_camera else None
        transforms.append(
            DetectionChange(camera_joints=per_camera, two_step=spec.filter_two_step)
        )
    return transforms
