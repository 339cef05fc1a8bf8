"""The adaptive background model in a training run (``--adapt-background``).

Each collected batch brings, per camera, the detector's small images and the
detections; ``BackgroundAdaptation`` masks a disc of ``adapt_mask_px`` around each
detection, measures the background error outside it (the drift, against its level
over the run's first ``adapt_every`` frames, which the autoencoders were pretrained
for) and hands the frames to an ``OnlineAdapter``, whose updates change the env's own
autoencoders in place (a synchronous collector's env lives in this process). The
background floor stays the pretrained one.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from fixrl import keys
from fixrl.config.learner import LearnerConfig
from fixrl.pretrain.adaptive import DriftSignal, OnlineAdapter, blob_keep
from fixrl.training.reward_env import autoencoders_of
from fixrl.transforms.anomaly import channel_error

IMAGES = {
    "gray": (keys.GRAY_LEFT, keys.GRAY_RIGHT),
    "rgb": (keys.COLOR_LEFT, keys.COLOR_RIGHT),
}
DETECTIONS = (keys.DETECTION_LEFT, keys.DETECTION_RIGHT)
CAMS = ("left", "right")


class BackgroundAdaptation:
    """Drift measurement and online updates of a training env's autoencoders."""

    def __init__(self, cfg: LearnerConfig, env: TransformedEnv):
        autoencoders = autoencoders_of(env)
        if autoencoders is None:
            raise ValueError("adapt_background: the training env has no detector")
        self.images = IMAGES[cfg.detector_input]
        self.size = autoencoders[0].config.image_size
        scale = self.size / cfg.image_size  # full-frame px -> the detector's
        self.scale, self.radius = scale, cfg.adapt_mask_px * scale
        self.autoencoders = autoencoders
        self.adapter = OnlineAdapter(
            autoencoders,
            lr=cfg.adapt_lr,
            every=cfg.adapt_every,
            batch=cfg.adapt_batch,
            updates=cfg.adapt_updates,
            memory=cfg.adapt_memory,
            seed=cfg.seed,
        )
        # the reference: the run's first frames, in the scene of the pretraining
        self.drift = DriftSignal(window=cfg.adapt_every)

    def __call__(self, batch: TensorDictBase) -> dict[str, float]:
        """Measure and store one batch of frames; update when due. The metrics."""
        nxt = batch.get("next")
        images, keeps = [], []
        for image_key, detection_key in zip(self.images, DETECTIONS, strict=True):
            image = nxt.get(image_key)
            images.append(image.reshape(-1, *image.shape[-3:]))
            centres = nxt.get(detection_key).reshape(-1, 2) * self.scale
            keeps.append(blob_keep(self.size, centres, self.radius))
        with torch.no_grad():
            pairs = zip(images, self.autoencoders, strict=True)
            errors = torch.stack([channel_error(x, ae(x)) for x, ae in pairs])
        keep = torch.stack(keeps)
        ratio = self.drift.update(errors, keep)
        metrics = {}
        if ratio is not None:
            named = zip(CAMS, ratio.tolist(), strict=True)
            metrics = {f"background_drift_{c}": r for c, r in named}
        self.adapter.observe(images, keeps)
        loss = self.adapter.step()
        if loss is not None:
            metrics["adapt_loss"] = loss
        return metrics

    def state_dict(self) -> dict:
        return {"adapter": self.adapter.state_dict(), "drift": self.drift.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.adapter.load_state_dict(state["adapter"])
        self.drift.load_state_dict(state["drift"])
