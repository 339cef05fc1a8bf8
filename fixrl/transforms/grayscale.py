"""``DownsampleGray``: camera RGB 200 x 200 -> gray 50 x 50 in [0, 1] (Fig. 4, step 1).

The same conversion (``to_gray``) builds the autoencoders' pretraining databases
(SII-C1a, ``fixrl.pretrain.data``), so the autoencoder sees at run time exactly the
images it was trained on.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch
from torchrl.data import Bounded, Composite

from fixrl import keys
from fixrl.transforms._observation import ObservationTransform

GRAY_SIZE = 50  # the paper's 50 x 50 grayscale images (SII-C1a)


def to_gray(image: np.ndarray, size: int = GRAY_SIZE) -> np.ndarray:
    """uint8 (H, W, 3) RGB -> uint8 (size, size) gray, OpenCV area interpolation.

    Area interpolation averages each output cell's pixels, so a small object keeps
    its contrast instead of aliasing away as with nearest/bilinear sampling.
    """
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return cv2.resize(gray, (size, size), interpolation=cv2.INTER_AREA)


def to_gray_batch(images: np.ndarray, size: int = GRAY_SIZE) -> np.ndarray:
    """uint8 (..., H, W, 3) -> uint8 (..., size, size), one ``to_gray`` per image."""
    flat = images.reshape(-1, *images.shape[-3:])
    out = np.empty((flat.shape[0], size, size), dtype=np.uint8)
    for i, image in enumerate(flat):  # OpenCV has no batched resize
        out[i] = to_gray(image, size)
    return out.reshape(*images.shape[:-3], size, size)


class DownsampleGray(ObservationTransform):
    """Per camera, uint8 (..., H, W, 3) pixels -> float32 (..., 1, size, size), [0, 1].

    Keyword Args:
        in_keys: the RGB images, default ``(PIXELS_LEFT, PIXELS_RIGHT)``.
        out_keys: the gray images, default ``(GRAY_LEFT, GRAY_RIGHT)``.
        size: side of the output images (50 in the paper).

    Works in ``reset`` and ``step`` of a ``TransformedEnv`` and, in ``forward`` (a
    replay buffer's transform), on the root and on the ``"next"`` entry.
    """

    def __init__(
        self,
        *,
        in_keys: Sequence = (keys.PIXELS_LEFT, keys.PIXELS_RIGHT),
        out_keys: Sequence = (keys.GRAY_LEFT, keys.GRAY_RIGHT),
        size: int = GRAY_SIZE,
    ):
        if len(in_keys) != len(out_keys):
            raise ValueError(
                f"in_keys {in_keys} and out_keys {out_keys} differ in length"
            )
        if size < 1:
            raise ValueError(f"size must be >= 1 px, got {size}")
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self.size = int(size)

    def _apply_transform(self, pixels: torch.Tensor) -> torch.Tensor:
        if pixels.dtype != torch.uint8 or pixels.shape[-1] != 3:
            raise ValueError(
                f"expected uint8 (..., H, W, 3) pixels, got {pixels.dtype} "
                f"{tuple(pixels.shape)}"
            )
        gray = to_gray_batch(pixels.detach().cpu().numpy(), self.size)
        out = torch.from_numpy(gray).to(pixels.device, torch.float32).div_(255.0)
        return out.unsqueeze(-3)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            spec = observation_spec[in_key]
            shape = (*spec.shape[:-3], 1, self.size, self.size)
            observation_spec[out_key] = Bounded(
                0.0, 1.0, shape, dtype=torch.float32, device=spec.device
            )
        return observation_spec
