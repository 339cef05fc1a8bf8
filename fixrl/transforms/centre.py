"""Where the object's centre is: the error-weighted centroid of the detected blob.

Beyond eq. 6. The KDE argmax P_k (eqs. 5-6) lands on the densest part of the largest
errors: on the object, but not at the projection of its centre of gravity when the
object's surface does not cover its centre (a torus's centre lies in its hole) or when
one end of an elongated object differs more from the table than the rest. The blob
estimate keeps P_k as the *seed* and returns the error-weighted mean of the connected
region of large error around it,

    P_O = sum_{i in B} E(i) P_i / sum_{i in B} E(i),
    B = the 8-connected component of {i : E(i) >= t} that holds the seed,
    t = ``rel_threshold`` x (the largest error within one pixel of the seed),

the centroid of the whole visible object: for a ring, its centre. ``AnomalyDetection``
selects it with ``center="blob"`` (docs/reward.md).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import torch
import torch.nn.functional as F

BLOB_THRESHOLD = 0.3  # t as a share of the error peak at the seed


@functools.lru_cache(maxsize=8)
def _pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.mgrid[0:h, 0:w]
    rows.flags.writeable = cols.flags.writeable = False
    return rows, cols


def blob_centroid(
    error_map: torch.Tensor,
    seeds: torch.Tensor,
    *,
    rel_threshold: float = BLOB_THRESHOLD,
) -> torch.Tensor:
    """(..., H, W) error maps, (..., 2) seeds (col, row) in map pixels -> (..., 2).

    Seeds and results are continuous map coordinates (pixel i spans [i, i + 1)), as
    ``kde_detect`` returns them. See the module docstring for the estimate.
    """
    if not 0.0 < rel_threshold <= 1.0:
        raise ValueError(f"rel_threshold must be in (0, 1], got {rel_threshold}")
    *lead, h, w = error_map.shape
    if seeds.shape != (*lead, 2):
        raise ValueError(
            f"seeds must have shape {(*lead, 2)} (one (col, row) per map), got "
            f"{tuple(seeds.shape)}"
        )
    maps = error_map.detach().reshape(-1, h, w).cpu().numpy()
    cells = seeds.detach().reshape(-1, 2).cpu().numpy()
    out = np.empty((len(maps), 2), np.float64)
    rows, cols = _pixel_grid(h, w)
    for b, (emap, seed) in enumerate(zip(maps, cells, strict=True)):
        if not np.isfinite(seed).all():
            out[b] = seed
            continue
        c = int(np.clip(np.floor(seed[0]), 0, w - 1))
        r = int(np.clip(np.floor(seed[1]), 0, h - 1))
        window = emap[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
        peak = float(window.max())
        if not peak > 0.0:  # a flat map: nothing to grow, keep the seed
            out[b] = seed
            continue
        wr, wc = np.unravel_index(int(window.argmax()), window.shape)
        r, c = max(r - 1, 0) + wr, max(c - 1, 0) + wc
        mask = (emap >= rel_threshold * peak).astype(np.uint8)
        _, labels = cv2.connectedComponents(mask, connectivity=8)
        blob = labels == labels[r, c]
        weight = emap[blob].astype(np.float64)
        total = weight.sum()
        out[b] = (
            (weight @ cols[blob]) / total + 0.5,
            (weight @ rows[blob]) / total + 0.5,
        )
    return torch.from_numpy(out).to(error_map.dtype).reshape(*lead, 2)


def peak_error(error: torch.Tensor, position: torch.Tensor) -> torch.Tensor:
    """(..., S, S) maps, (..., 2) map positions -> (...,) the largest error within one
    pixel of each position: how strongly the detected blob stands out."""
    *lead, h, w = error.shape
    pooled = F.max_pool2d(error.reshape(-1, 1, h, w), 3, stride=1, padding=1).reshape(
        -1, h * w
    )
    col = position[..., 0].reshape(-1).floor().long().clamp_(0, w - 1)
    row = position[..., 1].reshape(-1).floor().long().clamp_(0, h - 1)
    return pooled.gather(1, (row * w + col)[:, None]).reshape(lead)
