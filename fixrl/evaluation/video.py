"""Animated GIF of evaluation episodes, both views side by side (like Fig. 1).

Red cross: the image centre P_I. Green cross: the detected object position P_O
(when the env has an ``AnomalyDetection`` transform), else the true projection.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import imageio.v2 as imageio
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from fixrl import keys

RED, GREEN = (230, 30, 30), (30, 220, 30)


def draw_cross(image: np.ndarray, uv, color, size: int = 6, thickness: int = 2) -> None:
    """Draw a cross at (u, v) = (column, row) in the image's own pixels, in place."""
    if uv is None or not np.all(np.isfinite(uv)):
        return
    u, v = int(round(float(uv[0]))), int(round(float(uv[1])))
    cv2.line(image, (u - size, v), (u + size, v), color, thickness)
    cv2.line(image, (u, v - size), (u, v + size), color, thickness)


def annotated_views(td: TensorDictBase, full_size: int = 200) -> np.ndarray:
    """The two camera images of one step, with Fig. 1's crosses, side by side."""
    views = []
    for pix, det, truth in (
        (keys.PIXELS_LEFT, keys.DETECTION_LEFT, keys.PROJECTION_LEFT),
        (keys.PIXELS_RIGHT, keys.DETECTION_RIGHT, keys.PROJECTION_RIGHT),
    ):
        image = np.ascontiguousarray(td.get(pix).cpu().numpy())
        scale = image.shape[0] / full_size
        key = det if det in td.keys() else truth
        point = td.get(key).cpu().numpy() * scale
        draw_cross(image, (image.shape[1] / 2, image.shape[0] / 2), RED)
        draw_cross(image, point, GREEN)
        views.append(image)
    return np.concatenate(
        [views[0], np.full_like(views[0][:, :4], 255), views[1]], axis=1
    )


@torch.no_grad()
def record_episodes(
    env: EnvBase, policy, n_episodes: int, max_steps: int, path: Path, fps: int = 8
) -> Path:
    """Roll out ``n_episodes`` deterministic episodes and save them as one GIF."""
    frames = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(n_episodes):
            rollout = env.rollout(max_steps, policy, break_when_any_done=True)
            frames.append(annotated_views(rollout[0]))
            frames += [
                annotated_views(rollout[i].get("next")) for i in range(len(rollout))
            ]
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    return path
