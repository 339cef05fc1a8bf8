"""Colour augmentation of pi's colour images (beyond the paper).

A policy that reads colour images (``--policy-input rgb``) can tie its fixation to
the training objects' colours and fail on a new one. ``permute_colour_channels``
gives each sampled transition a random permutation of the R, G, B channels, the same
for both cameras and for s and s': the object's colour changes, its position in each
image and the stereo geometry do not, so the reward and the target stay true. Unlike
DrQ-v2's random shift, it never moves the target in the image.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase


def permute_colour_channels(
    batch: TensorDictBase, image_keys: tuple[str, ...]
) -> TensorDictBase:
    """``batch`` (N transitions) with each transition's colour channels permuted at
    random (global torch RNG), the same permutation for every key of ``image_keys``
    and its ``("next", key)``: (N, 3, H, W) images; returns a new tensordict."""
    out = batch.clone(recurse=False)
    out.set("next", batch.get("next").clone(recurse=False))
    n = batch.shape[0]
    order = torch.rand(n, 3).argsort(dim=1)  # one permutation per transition
    for key in (*image_keys, *(("next", k) for k in image_keys)):
        images = batch.get(key)
        if images.shape[-3] != 3:
            raise ValueError(
                f"colour augmentation needs (N, 3, H, W) images under {key!r}, got "
                f"{tuple(images.shape)}: use it with --policy-input rgb"
            )
        index = order.reshape(n, 3, 1, 1).expand_as(images)
        out.set(key, torch.gather(images, 1, index))
    return out
