"""Where the object's centre is: the centroid of the detected blob or of its silhouette.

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

Beyond that, ``center="silhouette"`` (``silhouette_centroid``) corrects two biases of
the error weighting. The error measures how far a pixel's colour is from the table's,
so within one object it follows the colour contrast, not the shape: the lit top of a
white sphere or a cylinder's top face outweighs its shaded side, and parts below
t x peak leave the blob. The silhouette estimate grows the blob B above down to the
background's own level, and lets the weights saturate inside the object:

    n   = the 95th percentile of E outside B dilated by ``SILHOUETTE_RING`` pixels
          (an object's faint parts beyond the ring, a few % of the map, stay out of it),
    t_l = min(max(``SILHOUETTE_LOW`` x peak, ``SILHOUETTE_NOISE`` x n), t x peak),
    S   = the 8-connected component of {i : E(i) >= t_l} that holds the seed,
    P_O = sum_{i in S} w(i) P_i / sum_{i in S} w(i),  w(i) = min(E(i), c x peak),

with c = ``SILHOUETTE_CAP``: the centroid of the object's silhouette, each pixel
counted once it clearly differs from the table, and still sub-pixel at the edges
(where w < c x peak). docs/results/detection/silhouette/ measures both estimates.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import torch
import torch.nn.functional as F

BLOB_THRESHOLD = 0.3  # t as a share of the error peak at the seed
SILHOUETTE_LOW = 0.1  # the silhouette's lowest threshold, a share of the peak
SILHOUETTE_NOISE = 2.0  # ... and its floor as a multiple of the background's level
SILHOUETTE_CAP = 0.5  # the weights saturate at this share of the peak
SILHOUETTE_RING = 3  # map pixels around the blob left out of the background's level
SILHOUETTE_QUANTILE = 0.95  # the background's level: this quantile of its errors


@functools.lru_cache(maxsize=8)
def _pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.mgrid[0:h, 0:w]
    rows.flags.writeable = cols.flags.writeable = False
    return rows, cols


def _check(error_map: torch.Tensor, seeds: torch.Tensor, rel_threshold: float):
    if not 0.0 < rel_threshold <= 1.0:
        raise ValueError(f"rel_threshold must be in (0, 1], got {rel_threshold}")
    *lead, h, w = error_map.shape
    if seeds.shape != (*lead, 2):
        raise ValueError(
            f"seeds must have shape {(*lead, 2)} (one (col, row) per map), got "
            f"{tuple(seeds.shape)}"
        )


def _blob(
    emap: np.ndarray, seed: np.ndarray, rel_threshold: float
) -> tuple[np.ndarray, float, tuple[int, int]] | None:
    """The blob B around one seed: (its mask, the peak error at the seed, the peak's
    (row, col)); None where the seed is not finite or the map is flat there."""
    h, w = emap.shape
    if not np.isfinite(seed).all():
        return None
    c = int(np.clip(np.floor(seed[0]), 0, w - 1))
    r = int(np.clip(np.floor(seed[1]), 0, h - 1))
    window = emap[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
    peak = float(window.max())
    if not peak > 0.0:  # a flat map: nothing to grow, keep the seed
        return None
    wr, wc = np.unravel_index(int(window.argmax()), window.shape)
    r, c = max(r - 1, 0) + wr, max(c - 1, 0) + wc
    return _component(emap >= rel_threshold * peak, r, c), peak, (r, c)


def _component(mask: np.ndarray, r: int, c: int) -> np.ndarray:
    """The 8-connected component of ``mask`` that holds pixel (r, c)."""
    _, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    return labels == labels[r, c]


def _weighted_mean(
    weight: np.ndarray, region: np.ndarray, rows: np.ndarray, cols: np.ndarray
) -> tuple[float, float]:
    """(col, row) of the ``weight``-weighted mean of the region's pixel centres."""
    w = weight[region].astype(np.float64)
    total = w.sum()
    return (w @ cols[region]) / total + 0.5, (w @ rows[region]) / total + 0.5


def _centroids(error_map, seeds, rel_threshold, estimate) -> torch.Tensor:
    """Apply ``estimate(emap, (mask, peak, (r, c)), rows, cols)`` to each map's blob;
    a map without a blob keeps its seed."""
    _check(error_map, seeds, rel_threshold)
    *lead, h, w = error_map.shape
    maps = error_map.detach().reshape(-1, h, w).cpu().numpy()
    cells = seeds.detach().reshape(-1, 2).cpu().numpy()
    out = np.empty((len(maps), 2), np.float64)
    rows, cols = _pixel_grid(h, w)
    for b, (emap, seed) in enumerate(zip(maps, cells, strict=True)):
        blob = _blob(emap, seed, rel_threshold)
        out[b] = seed if blob is None else estimate(emap, blob, rows, cols)
    return torch.from_numpy(out).to(error_map.dtype).reshape(*lead, 2)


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

    def estimate(emap, blob, rows, cols):
        mask, _, _ = blob
        return _weighted_mean(emap, mask, rows, cols)

    return _centroids(error_map, seeds, rel_threshold, estimate)


def silhouette_centroid(
    error_map: torch.Tensor,
    seeds: torch.Tensor,
    *,
    rel_threshold: float = BLOB_THRESHOLD,
    low: float = SILHOUETTE_LOW,
    noise_factor: float = SILHOUETTE_NOISE,
    cap: float = SILHOUETTE_CAP,
    ring: int = SILHOUETTE_RING,
) -> torch.Tensor:
    """As ``blob_centroid``, the centroid of the object's silhouette: the blob grown
    down to the background's level, with weights saturating at ``cap`` x its peak
    (the module docstring's second estimate)."""
    for name, value in (("low", low), ("cap", cap)):
        if not 0.0 < value <= 1.0:
            raise ValueError(f"{name} must be in (0, 1], got {value}")
    if not noise_factor >= 0.0:
        raise ValueError(f"noise_factor must be >= 0, got {noise_factor}")
    if not (isinstance(ring, int) and ring >= 0):
        raise ValueError(f"ring must be an integer >= 0 (map pixels), got {ring!r}")
    kernel = np.ones((2 * ring + 1, 2 * ring + 1), np.uint8)

    def estimate(emap, blob, rows, cols):
        mask, peak, (r, c) = blob
        near = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
        background = emap[~near]
        level = 0.0
        if background.size:  # its 95th percentile (the order statistic: 14x faster)
            k = int(SILHOUETTE_QUANTILE * (background.size - 1))
            level = float(np.partition(background, k)[k])
        grow = max(low * peak, noise_factor * level)
        # at or above the blob's own threshold, the region is the blob itself
        region = (
            mask if grow >= rel_threshold * peak else _component(emap >= grow, r, c)
        )
        return _weighted_mean(np.minimum(emap, cap * peak), region, rows, cols)

    return _centroids(error_map, seeds, rel_threshold, estimate)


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
