"""``DownsampleGray``: camera RGB 200 x 200 -> gray 50 x 50 in [0, 1] (Fig. 4, step 1).

``DownsampleColor`` (beyond the paper) keeps the three colour channels at 50 x 50: the
input of the colour anomaly detector (``--detector-input rgb``). ``FoveatedGray``
(beyond the paper) gives pi the gray frame and its centre at a finer scale
(``--policy-input fovea``).

The same conversion (``to_gray``) builds the autoencoders' pretraining databases
(SII-C1a, ``fixrl.pretrain.data``), so the autoencoder sees at run time exactly the
images it was trained on.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, get_args

import cv2
import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite

from fixrl import keys
from fixrl.constants import GRAY_SIZE
from fixrl.transforms._observation import ObservationTransform

# what the anomaly detector reads: the paper's gray images, or colour (beyond the
# paper: an object whose luminance matches the table's is invisible in gray)
DetectorInput = Literal["gray", "rgb"]
DETECTOR_INPUTS: tuple[str, ...] = get_args(DetectorInput)
CHANNELS = {"gray": 1, "rgb": 3}


def check_detector_input(mode: str) -> str:
    if mode not in DETECTOR_INPUTS:
        raise ValueError(
            f"detector input must be one of {DETECTOR_INPUTS}, got {mode!r}"
        )
    return mode


def to_gray(image: np.ndarray, size: int = GRAY_SIZE) -> np.ndarray:
    """uint8 (H, W, 3) RGB -> uint8 (size, size) gray, OpenCV area interpolation.

    Area interpolation averages each output cell's pixels, so a small object keeps
    its contrast instead of aliasing away as with nearest/bilinear sampling.
    """
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return cv2.resize(gray, (size, size), interpolation=cv2.INTER_AREA)


def to_small(image: np.ndarray, size: int = GRAY_SIZE, mode: str = "gray"):
    """uint8 (H, W, 3) RGB -> uint8 (C, size, size): ``to_gray`` (C = 1) or the RGB
    image area-resized (C = 3), channels first as the autoencoders read them."""
    if mode == "gray":
        return to_gray(image, size)[None]
    check_detector_input(mode)
    small = cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(small.transpose(2, 0, 1))


def per_image(images: np.ndarray, one, channels: int, size: int) -> np.ndarray:
    """uint8 (..., H, W, 3) -> uint8 (..., channels, size, size), ``one(image)`` on
    each image (OpenCV has no batched resize)."""
    flat = images.reshape(-1, *images.shape[-3:])
    out = np.empty((flat.shape[0], channels, size, size), dtype=np.uint8)
    for i, image in enumerate(flat):
        out[i] = one(image)
    return out.reshape(*images.shape[:-3], *out.shape[1:])


def to_small_batch(
    images: np.ndarray, size: int = GRAY_SIZE, mode: str = "gray"
) -> np.ndarray:
    """uint8 (..., H, W, 3) -> uint8 (..., C, size, size), one ``to_small`` each."""
    return per_image(images, lambda i: to_small(i, size, mode), CHANNELS[mode], size)


def to_gray_batch(images: np.ndarray, size: int = GRAY_SIZE) -> np.ndarray:
    """uint8 (..., H, W, 3) -> uint8 (..., size, size), one ``to_gray`` per image."""
    return to_small_batch(images, size, "gray")[..., 0, :, :]


class _Downsample(ObservationTransform):
    """Per camera, uint8 (..., H, W, 3) pixels -> float32 (..., C, size, size), [0, 1]
    (OpenCV area interpolation): the shared body of ``DownsampleGray`` (C = 1) and
    ``DownsampleColor`` (C = 3). Works in ``reset`` and ``step`` of a
    ``TransformedEnv`` and, in ``forward`` (a replay buffer's transform), on the root
    and on the ``"next"`` entry."""

    mode = "gray"
    channels = CHANNELS["gray"]
    default_out_keys = (keys.GRAY_LEFT, keys.GRAY_RIGHT)

    def __init__(
        self,
        *,
        in_keys: Sequence = (keys.PIXELS_LEFT, keys.PIXELS_RIGHT),
        out_keys: Sequence | None = None,
        size: int = GRAY_SIZE,
    ):
        out_keys = self.default_out_keys if out_keys is None else out_keys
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
        small = self._small(pixels.detach().cpu().numpy())
        return torch.from_numpy(small).to(pixels.device, torch.float32).div_(255.0)

    def _small(self, images: np.ndarray) -> np.ndarray:
        """uint8 (..., H, W, 3) -> uint8 (..., channels, size, size)."""
        return to_small_batch(images, self.size, self.mode)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            spec = observation_spec[in_key]
            shape = (*spec.shape[:-3], self.channels, self.size, self.size)
            observation_spec[out_key] = Bounded(
                0.0, 1.0, shape, dtype=torch.float32, device=spec.device
            )
        return observation_spec


class DownsampleGray(_Downsample):
    """Per camera, RGB pixels -> float32 (..., 1, size, size) gray images in [0, 1]
    (SII-C1a: the 50 x 50 gray images the networks and the paper's detector read),
    under ``(GRAY_LEFT, GRAY_RIGHT)`` by default.

    Keyword Args:
        in_keys: the RGB images, default ``(PIXELS_LEFT, PIXELS_RIGHT)``.
        out_keys: the gray images, default ``(GRAY_LEFT, GRAY_RIGHT)``.
        size: side of the output images (50 in the paper).
    """


class DownsampleColor(_Downsample):
    """Per camera, RGB pixels -> float32 (..., 3, size, size) colour images in [0, 1]
    for the colour anomaly detector (beyond the paper), under
    ``(COLOR_LEFT, COLOR_RIGHT)`` by default; the keyword arguments of
    ``DownsampleGray``."""

    mode = "rgb"
    channels = CHANNELS["rgb"]
    default_out_keys = (keys.COLOR_LEFT, keys.COLOR_RIGHT)


def to_fovea(image: np.ndarray, size: int = GRAY_SIZE, fovea: int = GRAY_SIZE):
    """uint8 (H, W, 3) RGB -> uint8 (2, size, size): the gray frame resized
    (``to_gray``) and its central ``fovea`` x ``fovea`` square at the same size
    (area interpolation when it shrinks, bilinear when it grows, none when the
    sizes match)."""
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    h, w = gray.shape
    if not 1 <= fovea <= min(h, w):
        raise ValueError(f"fovea must be in [1, {min(h, w)}] px, got {fovea}")
    top, left = (h - fovea) // 2, (w - fovea) // 2
    centre = gray[top : top + fovea, left : left + fovea]
    if fovea != size:
        grow = cv2.INTER_LINEAR if fovea < size else cv2.INTER_AREA
        centre = cv2.resize(centre, (size, size), interpolation=grow)
    whole = cv2.resize(gray, (size, size), interpolation=cv2.INTER_AREA)
    return np.stack([whole, centre])


class FoveatedGray(_Downsample):
    """Per camera, RGB pixels -> float32 (..., 2, size, size) gray in [0, 1] for pi
    and Q (beyond the paper, ``--policy-input fovea``), under
    ``(POLICY_FOVEA_LEFT, POLICY_FOVEA_RIGHT)`` by default: channel 0 the whole
    frame (``DownsampleGray``'s image), channel 1 its central ``fovea`` square at
    the same size (``to_fovea``).

    Fixation is judged at the image centre, where the whole frame's 50 x 50 image
    has one pixel per 4 x 4 camera pixels; a 50 px fovea shows that centre at the
    camera's own resolution. The centre is the optical axis, the same for every
    object and scene: no calibration, nothing learned.

    Keyword Args:
        fovea: side of the central square, camera pixels (50).
        in_keys, out_keys, size: as ``DownsampleGray``.
    """

    channels = 2
    default_out_keys = (keys.POLICY_FOVEA_LEFT, keys.POLICY_FOVEA_RIGHT)

    def __init__(self, *, fovea: int = GRAY_SIZE, **kwargs):
        super().__init__(**kwargs)
        if fovea < 1:
            raise ValueError(f"fovea must be >= 1 px, got {fovea}")
        self.fovea = int(fovea)

    def _small(self, images: np.ndarray) -> np.ndarray:
        one = lambda image: to_fovea(image, self.size, self.fovea)  # noqa: E731
        return per_image(images, one, self.channels, self.size)


_SMALL = (DownsampleGray(), DownsampleColor())


def small_views(
    left: np.ndarray, right: np.ndarray, joints: np.ndarray | torch.Tensor
) -> TensorDict:
    """One rendered stereo view (two H x W x 3 uint8 frames) and its joints as the
    detector reads them: the frames, the joints and both 50 x 50 small images (gray
    and colour), for a detector of either input outside an env (studies)."""
    td = TensorDict(
        {
            keys.PIXELS_LEFT: torch.from_numpy(left),
            keys.PIXELS_RIGHT: torch.from_numpy(right),
            keys.JOINTS: torch.as_tensor(joints, dtype=torch.float32),
        },
        [],
    )
    for small in _SMALL:
        td = small(td)
    return td
