"""The adaptive background model in a training run (``--adapt-background``).

Each collected batch brings, per camera, the detector's small images and the
detections; ``BackgroundAdaptation`` masks a disc of ``adapt_mask_px`` around each
detection (and, with ``adapt_trim``, each frame's most anomalous pixels above the
background floor), measures the background error outside it (the drift, against
its level over the run's first ``adapt_every`` frames, or with
``adapt_drift_reference='pretraining'`` against the pretrained empty scene's error
at each frame's pose) and hands the frames to an ``OnlineAdapter``, whose updates
change the env's own autoencoders in place (a synchronous collector's env lives in this
process; with ``adapt_overlap`` the updates run on a second thread and the env's
autoencoders take them one round later). The background floor, when the detector
has one, follows the adapted autoencoders (``FloorFollower``, at
``adapt_floor_rate``; 0 keeps the pretrained one). With ``adapt_pause_drift``,
``paused`` says when the drift is too high for the detections to be trusted: the
learner then stores and learns nothing. With ``adapt_hold``, a detection that jumps
against the move (the GP filter's test per camera) leaves the disc where it was
(``HeldCentres``), so that what it jumped to is learned rather than masked.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from fixrl import keys
from fixrl.config.learner import LearnerConfig
from fixrl.pretrain.adaptive import (
    DriftSignal,
    FloorFollower,
    HeldCentres,
    OnlineAdapter,
    blob_keep,
    trim_keep,
)
from fixrl.training.reward_env import (
    detection_of,
    load_detector_state,
    scene_detectors,
)

IMAGES = {
    "gray": (keys.GRAY_LEFT, keys.GRAY_RIGHT),
    "rgb": (keys.COLOR_LEFT, keys.COLOR_RIGHT),
}
DETECTIONS = (keys.DETECTION_LEFT, keys.DETECTION_RIGHT)
RAW_ERRORS = (keys.RAW_ERROR_MAP_LEFT, keys.RAW_ERROR_MAP_RIGHT)
CAMS = ("left", "right")


class BackgroundAdaptation:
    """Drift measurement and online updates of a training env's autoencoders."""

    def __init__(self, cfg: LearnerConfig, env: TransformedEnv, gp_filter=None):
        detection = detection_of(env)
        if detection is None:
            raise ValueError("adapt_background: the training env has no detector")
        autoencoders = list(detection.autoencoders)
        self.images = IMAGES[cfg.detector_input]
        self.size = autoencoders[0].config.image_size
        scale = self.size / cfg.image_size  # full-frame px -> the detector's
        self.scale, self.radius = scale, cfg.adapt_mask_px * scale
        self.autoencoders = autoencoders
        if cfg.adapt_overlap:  # the rounds' thread must not see the flag switch
            detection.leave_global_flags()
        self.adapter = OnlineAdapter(
            autoencoders,
            lr=cfg.adapt_lr,
            every=cfg.adapt_every,
            batch=cfg.adapt_batch,
            updates=cfg.adapt_updates,
            memory=cfg.adapt_memory,
            seed=cfg.seed,
            overlap=cfg.adapt_overlap,
        )
        self.drift = DriftSignal(window=cfg.adapt_every)
        background = detection.background
        self.background, self.trim = background, cfg.adapt_trim
        self.pause_above = cfg.adapt_pause_drift
        self.gp_filter, self.hold = gp_filter, None
        if cfg.adapt_hold:
            if gp_filter is None:
                raise ValueError(
                    "adapt_hold reads the GP filter's test per camera: pass the "
                    "run's filter (the weak reward's)"
                )
            self.hold = HeldCentres(len(CAMS), release_px=cfg.filter_threshold_px)
        self.paused_steps = 0  # env steps whose transitions were not learned from
        self.floor = (
            FloorFollower(background, rate=cfg.adapt_floor_rate)
            if background is not None and cfg.adapt_floor_rate > 0
            else None
        )
        # the drift's reference: the run's first frames, or the empty scene's error
        # at each frame's pose, as pretraining measured it (a copy, when the floor
        # follows the adaptation)
        self.pretrained = None
        if cfg.adapt_drift_reference == "pretraining":
            if background is None:
                raise ValueError(
                    "adapt_drift_reference='pretraining' needs the detector's "
                    "background floor (--detector-floor true)"
                )
            follows = self.floor is not None
            self.pretrained = copy.deepcopy(background) if follows else background

    def __call__(self, batch: TensorDictBase) -> dict[str, float]:
        """Measure and store one batch of frames; update when due. The metrics."""
        nxt = batch.get("next")
        centres = torch.stack([nxt.get(k).reshape(-1, 2) for k in DETECTIONS])
        if self.hold is not None:  # through a jump, the disc stays on the target
            before = torch.stack([batch.get(k).reshape(-1, 2) for k in DETECTIONS])
            jumps = self.gp_filter.jumps(nxt).T
            done = nxt.get("done").reshape(-1)
            centres = self.hold.centres(before, centres, jumps, done)
        images, keeps, errors = [], [], []
        for c, (image_key, raw_key) in enumerate(
            zip(self.images, RAW_ERRORS, strict=True)
        ):
            image = nxt.get(image_key)
            images.append(image.reshape(-1, *image.shape[-3:]))
            keeps.append(blob_keep(self.size, centres[c] * self.scale, self.radius))
            # the autoencoders' own error, before the floor: the detector's pass
            errors.append(nxt.get(raw_key).reshape(-1, self.size, self.size))
        errors = torch.stack(errors)
        q = nxt.get(keys.JOINTS).reshape(-1, 3)
        if self.trim > 0:  # the target, also where the detection missed it
            for c in range(len(CAMS)):
                residual = errors[c]
                if self.background is not None:
                    floor = self.background.floor(c, q[:, c], q[:, 2])
                    residual = residual - floor
                keeps[c] = trim_keep(residual, keeps[c], self.trim)
        keep = torch.stack(keeps)
        if self.floor is not None:  # the empty scene's error, as the models see it
            for c in range(len(CAMS)):
                self.floor.observe(c, q[:, c], q[:, 2], errors[c], keep[c])
        expected = None
        if self.pretrained is not None:
            expected = torch.stack(
                [self.pretrained.view(c, q[:, c], q[:, 2]) for c in range(len(CAMS))]
            )
        ratio = self.drift.update(errors, keep, expected)
        metrics = {}
        if ratio is not None:
            named = zip(CAMS, ratio.tolist(), strict=True)
            metrics = {f"background_drift_{c}": r for c, r in named}
        if self.paused:
            self.paused_steps += batch.numel()
        if self.pause_above:
            metrics["paused_steps"] = float(self.paused_steps)
        if self.hold is not None:
            metrics["held_frames"] = float(self.hold.held_frames)
        self.adapter.observe(images, keeps)
        loss = self.adapter.step()
        if loss is not None:
            metrics["adapt_loss"] = loss
        return metrics

    def close(self) -> None:
        """Wait for a round of updates still running (``adapt_overlap``)."""
        self.adapter.wait()

    @property
    def paused(self) -> bool:
        """Whether the latest drift of either camera is above ``adapt_pause_drift``
        (never while the drift's reference is being measured, nor when 0)."""
        ratio = self.drift.ratio
        return bool(
            self.pause_above and ratio is not None and ratio.max() > self.pause_above
        )

    def state_dict(self) -> dict:
        state = {
            "adapter": self.adapter.state_dict(),
            "drift": self.drift.state_dict(),
            "paused_steps": self.paused_steps,
        }
        if self.floor is not None:
            state["floor"] = self.floor.state_dict()
        if self.hold is not None:
            state["hold"] = self.hold.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.adapter.load_state_dict(state["adapter"])
        self.drift.load_state_dict(state["drift"])
        self.paused_steps = int(state.get("paused_steps", 0))  # older checkpoints
        if self.floor is not None:
            self.floor.load_state_dict(state["floor"])
        if self.hold is not None:
            self.hold.load_state_dict(state["hold"])


class RepretrainedDetectors:
    """The upper bound of a changing scene (``--repretrain-on-change``): the env's
    detector becomes, at each scene change, the one pretrained on the new empty
    scene. Its autoencoders' weights and floor maps are copied into the env's own in
    place (a synchronous collector's env lives in this process); ``show(version)``
    is called with each collected batch's scene version, so the swap lags the
    change by at most one batch."""

    def __init__(self, cfg: LearnerConfig, env: TransformedEnv, version: int = 0):
        if detection_of(env) is None:
            raise ValueError("repretrain_on_change: the training env has no detector")
        self.env = env
        self.versions = [
            {
                "autoencoders": [ae.state_dict() for ae in aes],
                "floor": None
                if floor is None
                else [getattr(floor, f"maps_{c}") for c in range(floor.n_cameras)],
            }
            for aes, floor in scene_detectors(cfg)
        ]
        self.version = 0
        self.show(version)

    def show(self, version: int) -> bool:
        """Swap to the detector of scene ``version``; True when it changed."""
        if version == self.version:
            return False
        load_detector_state(self.env, self.versions[version])
        self.version = version
        return True
