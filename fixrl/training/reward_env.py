"""The env of each reward case: ``StereoFixationEnv`` + its TorchRL transforms.

``build_env`` is the one place where a reward case becomes a ``Compose`` of
transforms (SIII-C): the weak reward's gray -> detection -> eqs. 7-8 -> vergence ->
Delta Det, or the supervised eqs. 9-10. ``TrainEnvMaker`` is the picklable factory an
asynchronous collector calls in its worker; ``make_gp_filter`` is Algorithm 1's
filter, which runs on the collected batches in the learner's process.
"""

from __future__ import annotations

import dataclasses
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
from fixrl.config.learner import ANOMALY_INPUTS, LearnerConfig
from fixrl.config.scene_options import parse_scene, parse_scene_changes, scene_at
from fixrl.envs import StereoFixationEnv
from fixrl.envs.scene_variation import SceneConfig, scene_sequence
from fixrl.pretrain import load_background, load_or_pretrain_autoencoders
from fixrl.transforms import (
    AnomalyDetection,
    DownsampleColor,
    DownsampleGray,
    FoveatedGray,
)
from fixrl.transforms.error_map_images import ErrorMapImages
from fixrl.transforms.gp_filter import GPOutlierFilter
from fixrl.transforms.pipeline import (
    RewardSpec,
    reward_transforms,
)


def build_env(
    cfg: LearnerConfig,
    *,
    object_set: str,
    seed: int,
    training: bool,
    detect: bool | None = None,
    autoencoders=None,
    scene_step: int | None = None,
    detector: dict | None = None,
) -> TransformedEnv:
    """The env and the transforms of the reward case, in one ``Compose``.

    filtered / noisy: gray -> detection -> eqs. 7-8 -> vergence -> Delta Det;
    supervised: eqs. 9-10 from the true projection. The GP filter that reads Delta Det
    (``make_gp_filter``) runs in the learner's process on the collected transitions,
    so that an asynchronous collector can render in another process while the filter
    state stays where it is checkpointed. Training envs drop the RGB pixels once the
    gray images are made (nothing downstream reads them). Evaluation envs
    (``training=False``) need only the gray images (and keep the pixels, for videos).
    With ``--policy-input anomaly`` / ``gray_anomaly`` every env runs the detector,
    whose error maps ``ErrorMapImages`` turns into pi's images.

    The scene (``cfg.scene``): a training env starts in it and applies
    ``cfg.scene_changes`` at their steps; an evaluation env shows the scene at
    training step ``scene_step`` (None: after the last change). The autoencoders
    are the starting scene's, unless ``detector`` (``detector_state`` of a run whose
    detector adapted or was re-pretrained) gives the run's own.
    """
    start = parse_scene(cfg.scene)
    changes = parse_scene_changes(cfg.scene_changes)
    base = StereoFixationEnv(
        object_set,
        seed=seed,
        max_steps=cfg.episode_steps,
        image_size=cfg.image_size,
        max_step_rad=cfg.max_step_rad,
        scene=start if training else scene_at(start, changes, scene_step),
        scene_changes=changes if training else (),
        object_scales=cfg.object_scales if training else (1.0,),
    )
    # pi's input: the paper's 50 x 50 gray images, or beyond it another size,
    # colour images or foveated gray ones (the detector, if gray, then makes its own
    # gray images), or the detector's error maps (made after the detection)
    anomaly = cfg.policy_input in ANOMALY_INPUTS
    gray = cfg.policy_input in ("gray", "gray_anomaly")
    transforms: list[Transform] = [InitTracker(), *policy_transforms(cfg)]
    spec = dataclasses.replace(reward_spec(cfg), error_maps=anomaly)
    if detect is None:
        detect = training and spec.needs_autoencoders
    detect = detect or anomaly  # pi reads the detector's maps
    aes = floor = None
    if detect:
        learnt = _starting_scene_hash(cfg, base)
        aes = autoencoders or _autoencoders(cfg, learnt)
        floor = (
            load_background(learnt, **autoencoder_variant(cfg))
            if cfg.detector_floor
            else None
        )
    own_detector = detect and not (training and spec.needs_autoencoders)
    if own_detector:  # the detections (and maps) without the reward's detector
        transforms += spec.detector(aes, background=floor, gray_present=gray)
    if training:  # the reward case (fixrl.transforms.pipeline: one builder)
        transforms += reward_transforms(
            spec, autoencoders=aes, background=floor, seed=seed, gray_present=gray
        )
        dropped = [keys.PIXELS_LEFT, keys.PIXELS_RIGHT]
        # the colour images are dropped once detected, unless the adaptive
        # background model learns from them
        rgb = spec.needs_autoencoders and cfg.detector_input == "rgb"
        if rgb and not cfg.adapt_background:
            dropped += [keys.COLOR_LEFT, keys.COLOR_RIGHT]
        transforms += [RewardSum(), ExcludeTransform(*dropped)]
    if anomaly:  # after the detector, whichever made the maps
        transforms.append(ErrorMapImages(with_gray=cfg.policy_input == "gray_anomaly"))
    env = TransformedEnv(base, Compose(*transforms))
    if detector is not None:
        load_detector_state(env, detector)
    return env


def policy_transforms(cfg: LearnerConfig) -> list[Transform]:
    """The transforms that make pi's images under ``cfg.policy_input`` before the
    detection (none for 'anomaly': its images are the detector's maps)."""
    size = cfg.policy_image_size
    if cfg.policy_input == "anomaly":
        return []
    if cfg.policy_input in ("gray", "gray_anomaly"):  # the maps' companion
        return [DownsampleGray(size=size)]
    if cfg.policy_input == "fovea":
        return [FoveatedGray(size=size, fovea=cfg.policy_fovea_px)]
    return [
        DownsampleColor(
            size=size, out_keys=(keys.POLICY_COLOR_LEFT, keys.POLICY_COLOR_RIGHT)
        )
    ]


def reward_spec(cfg: LearnerConfig) -> RewardSpec:
    """The reward case of a learner config: filtered and noisy share the weak reward
    (they differ in what the GP filter does with it)."""
    weak = cfg.reward in ("filtered", "noisy")
    return RewardSpec(
        reward="weak" if weak else "supervised",
        detection=cfg.detection,
        detector_input=cfg.detector_input,
        detector_center=cfg.detector_center,
        impulse_rate=cfg.impulse_rate,
        impulse_run_length=cfg.impulse_run_length,
        median_window=cfg.reward_median_window,
        vergence_penalty=cfg.vergence_penalty,
        reward_exponent=cfg.reward_exponent,
        filter_per_camera=cfg.filter_per_camera,
        filter_two_step=cfg.filter_two_step,
        raw_error_maps=cfg.adapt_background,  # the adaptation reads them
    )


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
    calls in its worker process. ``generator_state`` and ``scene_state`` (the env's
    episode generator and scene state, from a checkpoint) and ``detector`` make a
    resumed synchronous run replay the same episodes in the same scenes;
    ``start_step`` has an asynchronous one's fresh env count the scene's steps from
    the checkpoint's."""

    cfg: LearnerConfig
    seed: int
    autoencoders: object = None
    detector: dict | None = None
    """The run's detector at a checkpoint (``detector_state``) when it changes during
    the run: a resumed env starts with it, so its first observation (pi's error
    maps) is the uninterrupted run's."""
    generator_state: object = None
    scene_state: object = None
    start_step: int = 0
    render_threads: int | None = None
    """Mesa llvmpipe rasterizer threads (``LP_NUM_THREADS``) of the process that
    calls this; set before its first GL context. 1 in an async worker: a second
    render thread steals the learner's core (async training was faster with one,
    docs/learner.md), although alone two threads render faster."""

    def __call__(self) -> TransformedEnv:
        if self.render_threads is not None:
            os.environ["LP_NUM_THREADS"] = str(self.render_threads)
        env = build_env(
            self.cfg,
            object_set="train",
            seed=self.seed,
            training=True,
            autoencoders=self.autoencoders,
            detector=self.detector,
        )
        if self.generator_state is not None:
            env.base_env.set_generator_state(self.generator_state)
        if self.scene_state is not None:
            env.base_env.set_scene_state(self.scene_state)
        elif self.start_step and self.cfg.scene_changes:
            env.base_env.start_scene_at(self.start_step)
        return env


def _starting_scene_hash(cfg: LearnerConfig, base: StereoFixationEnv) -> str:
    """The hash of the scene the run starts in, whose autoencoders and background
    floor every env of the run uses (an evaluation env may show a changed one)."""
    start = parse_scene(cfg.scene)
    if base.sim.scene == start:
        return base.sim.scene_hash()
    return scene_hash(cfg, start)


def scene_hash(cfg: LearnerConfig, scene: SceneConfig) -> str:
    """The hash that names the autoencoders and floor of ``scene``'s empty table."""
    other = StereoFixationEnv("train", image_size=cfg.image_size, scene=scene)
    learnt = other.sim.scene_hash()
    other.close()
    return learnt


def autoencoder_variant(cfg: LearnerConfig) -> dict:
    """Which of a scene's cached autoencoders the run reads: their input and, for
    denoising ones, their occluders (the keywords of ``load_autoencoders``)."""
    return dict(
        detector_input=cfg.detector_input,
        occluders=cfg.ae_occluders,
        occluder_size=cfg.ae_occluder_size,
    )


def _autoencoders(cfg: LearnerConfig, learnt: str, scene: SceneConfig | None = None):
    """The pretrained per-camera autoencoders of the scene hashed ``learnt`` (the
    run's starting scene, or ``scene``); trains them first if none match."""
    return load_or_pretrain_autoencoders(
        learnt,
        cfg.image_size,
        **autoencoder_variant(cfg),
        ae_grid=cfg.ae_grid,
        ae_epochs=cfg.ae_epochs or None,
        progress=cfg.progress,
        scene=parse_scene(cfg.scene) if scene is None else scene,
    )


def scene_detectors(cfg: LearnerConfig) -> list[tuple[list, object]]:
    """Per scene version of the run (its start, then after each change): the
    autoencoders pretrained on that empty scene and its background floor (None
    without ``detector_floor``); pretrained first where none are cached."""
    scenes = scene_sequence(
        parse_scene(cfg.scene), parse_scene_changes(cfg.scene_changes)
    )
    out = []
    for scene in scenes:
        learnt = scene_hash(cfg, scene)
        aes = list(_autoencoders(cfg, learnt, scene))
        floor = (
            load_background(learnt, **autoencoder_variant(cfg))
            if cfg.detector_floor
            else None
        )
        out.append((aes, floor))
    return out


def detection_of(env: TransformedEnv) -> AnomalyDetection | None:
    """An env's ``AnomalyDetection`` transform (None without one)."""
    found = [t for t in env.transform if isinstance(t, AnomalyDetection)]
    return found[0] if found else None


def detector_state(env: TransformedEnv) -> dict | None:
    """A copy of what an env's detector has learnt: its autoencoders' weights and
    its background floor's maps (None without a detector). What a run whose
    detector changes (``--adapt-background``, ``--repretrain-on-change``) hands to
    its evaluations, so that pi's error maps come from the detector it learnt with."""
    detection = detection_of(env)
    if detection is None:
        return None
    background = detection.background
    return {
        "autoencoders": [
            {k: v.detach().clone() for k, v in ae.state_dict().items()}
            for ae in detection.autoencoders
        ],
        "floor": None
        if background is None
        else [
            getattr(background, f"maps_{c}").clone()
            for c in range(background.n_cameras)
        ],
    }


def load_detector_state(env: TransformedEnv, state: dict) -> None:
    """Copy ``detector_state`` into an env's detector in place (nothing happens to
    an env without one: its policy reads no error map)."""
    detection = detection_of(env)
    if detection is None:
        return
    for ae, weights in zip(detection.autoencoders, state["autoencoders"], strict=True):
        ae.load_state_dict(weights)
    background, floor = detection.background, state["floor"]
    if (background is None) != (floor is None):
        raise ValueError(
            "the detector state and the env disagree on the background floor "
            f"(state: {'none' if floor is None else 'maps'}, env: "
            f"{'none' if background is None else 'maps'}): build the env with the "
            "run's --detector-floor"
        )
    if background is not None:
        for c, maps in enumerate(floor):
            getattr(background, f"maps_{c}").copy_(maps)


def autoencoders_of(env: TransformedEnv):
    """The autoencoders an env's ``AnomalyDetection`` uses (None without one)."""
    detection = detection_of(env)
    return list(detection.autoencoders) if detection is not None else None
