"""The env of each reward case: ``StereoFixationEnv`` + its TorchRL transforms.

``build_env`` is the one place where a reward case becomes a ``Compose`` of
transforms (SIII-C): the weak reward's gray -> detection -> eqs. 7-8 -> vergence ->
Delta Det, or the supervised eqs. 9-10. ``TrainEnvMaker`` is the picklable factory an
asynchronous collector calls in its worker; ``make_gp_filter`` is Algorithm 1's
filter, which runs on the collected batches in the learner's process.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from torchrl.envs import (
    Compose,
    ExcludeTransform,
    InitTracker,
    RewardSum,
    Transform,
    TransformedEnv,
)

from fixrl import keys
from fixrl.envs import StereoFixationEnv
from fixrl.pretrain import load_background, load_or_pretrain_autoencoders
from fixrl.training.learner_config import LearnerConfig
from fixrl.transforms import (
    AnomalyDetection,
    DownsampleColor,
    DownsampleGray,
    FixationReward,
    VergencePenalty,
)
from fixrl.transforms.detection_change import CAMERA_JOINTS, DetectionChange
from fixrl.transforms.gp_filter import GPOutlierFilter
from fixrl.transforms.impulse_noise import ImpulseNoise
from fixrl.transforms.reward_median import RewardMedianFilter


def build_env(
    cfg: LearnerConfig,
    *,
    object_set: str,
    seed: int,
    training: bool,
    detect: bool | None = None,
    autoencoders=None,
) -> TransformedEnv:
    """The env and the transforms of the reward case, in one ``Compose``.

    filtered / noisy: gray -> detection -> eqs. 7-8 -> vergence -> Delta Det;
    supervised: eqs. 9-10 from the true projection. The GP filter that reads Delta Det
    (``make_gp_filter``) runs in the learner's process on the collected transitions,
    so that an asynchronous collector can render in another process while the filter
    state stays where it is checkpointed. Training envs drop the RGB pixels once the
    gray images are made (nothing downstream reads them). Evaluation envs
    (``training=False``) need only the gray images (and keep the pixels, for videos).
    """
    base = StereoFixationEnv(
        object_set,
        seed=seed,
        max_steps=cfg.episode_steps,
        image_size=cfg.image_size,
        max_step_rad=cfg.max_step_rad,
    )
    transforms: list[Transform] = [InitTracker(), DownsampleGray()]
    weak = cfg.reward in ("filtered", "noisy")
    colour = cfg.detector_input == "rgb"
    exact = cfg.detection == "exact"
    if detect if detect is not None else (training and weak and not exact):
        if colour:  # the colour detector's own 3-channel images
            transforms.append(DownsampleColor())
        aes = autoencoders or _autoencoders(cfg, base)
        floor = (
            load_background(base.sim.scene_hash(), detector_input=cfg.detector_input)
            if cfg.detector_floor
            else None
        )
        transforms.append(
            AnomalyDetection(aes, center=cfg.detector_center, background=floor)
        )
    if training and weak and (exact or cfg.impulse_rate > 0):
        # beyond the paper: impulses at a known rate on the exact (or detected) P_O
        source = (
            (keys.PROJECTION_LEFT, keys.PROJECTION_RIGHT)
            if exact
            else (keys.DETECTION_LEFT, keys.DETECTION_RIGHT)
        )
        transforms.append(
            ImpulseNoise(
                rate=cfg.impulse_rate,
                run_length=cfg.impulse_run_length,
                in_keys=source,
                seed=seed,
            )
        )
    if training:
        transforms.append(FixationReward() if weak else FixationReward.supervised())
        if cfg.reward_median_window:  # beyond the paper (ablation case median_reward)
            transforms.append(RewardMedianFilter(window=cfg.reward_median_window))
        if cfg.vergence_penalty:
            transforms.append(VergencePenalty())
        if weak:
            per_camera = CAMERA_JOINTS if cfg.filter_per_camera else None
            transforms.append(
                DetectionChange(camera_joints=per_camera, two_step=cfg.filter_two_step)
            )
        dropped = [keys.PIXELS_LEFT, keys.PIXELS_RIGHT]
        if colour and weak and not exact:
            dropped += [keys.COLOR_LEFT, keys.COLOR_RIGHT]
        transforms += [RewardSum(), ExcludeTransform(*dropped)]
    return TransformedEnv(base, Compose(*transforms))


def make_gp_filter(
    cfg: LearnerConfig, *, auto_fit: bool = False
) -> GPOutlierFilter | None:
    """Algorithm 1's filter for the weak reward cases (a pass-through for 'noisy',
    which still fits the GP and counts what it would drop); None for 'supervised'.
    ``auto_fit=False``: the training loop fits it when ``fit_due`` (line 16)."""
    if cfg.reward not in ("filtered", "noisy"):
        return None
    return GPOutlierFilter(
        n_gp=cfg.n_gp,
        threshold_px=cfg.filter_threshold_px,
        enabled=cfg.reward == "filtered",
        trim_iterations=cfg.filter_trim,
        likelihood=cfg.gp_likelihood,
        two_step=cfg.filter_two_step,
        auto_fit=auto_fit,
    )


@dataclass
class TrainEnvMaker:
    """Picklable ``build_env`` for a training env: what an asynchronous collector
    calls in its worker process. ``generator_state`` (the env's episode generator,
    from a checkpoint) makes a resumed synchronous run replay the same episodes."""

    cfg: LearnerConfig
    seed: int
    autoencoders: object = None
    generator_state: object = None
    render_threads: int | None = None
    """Mesa llvmpipe rasterizer threads (``LP_NUM_THREADS``) of the process that
    calls this; set before its first GL context. 1 in an async worker: a second
    render thread steals the learner's core (async training 56 -> 60 it/s here),
    although alone two threads render faster."""

    def __call__(self) -> TransformedEnv:
        if self.render_threads is not None:
            os.environ["LP_NUM_THREADS"] = str(self.render_threads)
        env = build_env(
            self.cfg,
            object_set="train",
            seed=self.seed,
            training=True,
            autoencoders=self.autoencoders,
        )
        if self.generator_state is not None:
            env.base_env.set_generator_state(self.generator_state)
        return env


def _autoencoders(cfg: LearnerConfig, base: StereoFixationEnv):
    """The pretrained per-camera autoencoders; trains them first if none match."""
    return load_or_pretrain_autoencoders(
        base.sim.scene_hash(),
        cfg.image_size,
        detector_input=cfg.detector_input,
        ae_grid=cfg.ae_grid,
        ae_epochs=cfg.ae_epochs or None,
        progress=cfg.progress,
    )


def autoencoders_of(env: TransformedEnv):
    """The autoencoders an env's ``AnomalyDetection`` uses (None without one)."""
    found = [t for t in env.transform if isinstance(t, AnomalyDetection)]
    return list(found[0].autoencoders) if found else None
