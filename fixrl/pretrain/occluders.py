"""Random occluders for a denoising autoencoder (beyond the paper).

The paper's autoencoder learns the empty table by reconstructing it (SII-C1a). Its
code is one global vector, so a large object of a colour far from the table's moves
the code, and the reconstruction degrades over the whole view: the error then lights
up the table's edges away from the object, and the detector loses it
(``docs/results/detection/eval_set/``). Trained to give the clean render back from a
render with a random patch pasted in, the autoencoder learns to reconstruct the
empty table *through* an object, with no object model and no label: the patches are
ellipses and boxes of random size, aspect, rotation, colour and shading, over the
whole image.

``occlude`` pastes them; ``train_autoencoder`` applies it to a share of each batch's
inputs (``PretrainConfig.occluders``) while the loss's target stays the clean image.
"""

from __future__ import annotations

import math

import torch

OCCLUDER_SIZE = 0.5
"""The default largest occluder's diameter, as a share of the image side (a large
object's near fixation; ``PretrainConfig.occluder_size``)."""
MIN_OCCLUDER_SIZE = 0.04
"""The smallest occluder's diameter, as a share of the image side (2 px at 50)."""
SHADING = 0.5
"""Largest relative change of an occluder's colour across its radius (a lit side)."""


def occlude(
    images: torch.Tensor,
    fraction: float,
    max_size: float,
    generator: torch.Generator,
) -> torch.Tensor:
    """(B, C, S, S) images in [0, 1] -> a copy in which each image, with probability
    ``fraction``, carries one random occluder of diameter at most ``max_size`` of the
    side; the others are returned unchanged (the input itself when none is drawn, and
    without a draw from ``generator`` when ``fraction`` is 0).

    An occluder is an ellipse or a box (one in two), its diameters uniform in
    [MIN_OCCLUDER_SIZE, max_size] of the side, rotated uniformly, centred uniformly
    over the image (it may leave it), of a uniform random colour with a linear shading
    of at most ``SHADING`` across its radius in a random direction.
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction must be in [0, 1], got {fraction}")
    if not MIN_OCCLUDER_SIZE <= max_size <= 1.0:
        raise ValueError(
            f"max_size must be in [{MIN_OCCLUDER_SIZE}, 1] (a share of the image "
            f"side), got {max_size}"
        )
    if fraction == 0:  # the paper's loss: no draw, the batch itself
        return images
    b, c, s = images.shape[0], images.shape[1], images.shape[-1]
    picked = torch.rand(b, generator=generator) < fraction
    n = int(picked.sum())
    if n == 0:
        return images
    draw = lambda *shape: torch.rand(*shape, generator=generator)  # noqa: E731
    radii = (MIN_OCCLUDER_SIZE + (max_size - MIN_OCCLUDER_SIZE) * draw(n, 2)) * s / 2
    centre = draw(n, 2) * s
    angle = draw(n) * math.pi
    is_box = draw(n) < 0.5
    colour = draw(n, c)
    shade, shade_angle = (2 * draw(n) - 1) * SHADING, draw(n) * 2 * math.pi
    pixel = torch.arange(s, dtype=images.dtype) + 0.5
    dy = pixel.view(1, s, 1) - centre[:, 0].view(n, 1, 1)
    dx = pixel.view(1, 1, s) - centre[:, 1].view(n, 1, 1)
    cos, sin = angle.cos().view(n, 1, 1), angle.sin().view(n, 1, 1)
    u = (dx * cos + dy * sin) / radii[:, 1].view(n, 1, 1)
    v = (dy * cos - dx * sin) / radii[:, 0].view(n, 1, 1)
    inside = torch.where(
        is_box.view(n, 1, 1), torch.maximum(u.abs(), v.abs()) <= 1, u * u + v * v <= 1
    )
    along = u * shade_angle.cos().view(n, 1, 1) + v * shade_angle.sin().view(n, 1, 1)
    patch = colour.view(n, c, 1, 1) * (1 + shade.view(n, 1, 1) * along).unsqueeze(1)
    out = images.clone()
    out[picked] = torch.where(inside.unsqueeze(1), patch.clamp(0, 1), images[picked])
    return out
