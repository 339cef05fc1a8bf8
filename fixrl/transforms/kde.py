"""Eqs. 5-6: the kernel density of the N largest errors and its argmax, P_O = P_k.

``kde_detect`` is the detector's core (used by ``AnomalyDetection``); see that module
for the equations and the refinement beyond eq. 6.
"""

from __future__ import annotations

import math

import torch

N_TOP = 150  # N of eq. 6


def kde_detect(
    error_map: torch.Tensor,
    *,
    n_top: int = N_TOP,
    bandwidth: float = 1.0,
    squared_norm: bool = True,
    refine_steps: int = 0,
    refine_bandwidth: float | None = None,
) -> torch.Tensor:
    """Eqs. 5-6 on (..., H, W) error maps -> (..., 2) positions (col, row) of P_O.

    Returned positions are pixel centres of the map, (col + 0.5, row + 0.5).
    ``refine_steps`` > 0 (a refinement beyond eq. 6, off by default) moves P_O = P_k
    by that many mean-shift steps x <- sum_j I(j) G(P_j - x) P_j / sum_j I(j) G(P_j - x)
    over the same N weighted points, G a Gaussian of sd ``refine_bandwidth`` map
    pixels (default ``bandwidth``): the error-weighted mean of the points near the
    argmax, a sub-pixel position instead of the bare cell centre.
    """
    if refine_steps < 0:
        raise ValueError(f"refine_steps must be >= 0, got {refine_steps}")
    refine_bandwidth = bandwidth if refine_bandwidth is None else refine_bandwidth
    if not refine_bandwidth > 0:
        raise ValueError(f"refine_bandwidth must be > 0, got {refine_bandwidth}")
    *lead, h, w = error_map.shape
    if not 1 <= n_top <= h * w:
        raise ValueError(f"n_top must be in [1, {h * w}], got {n_top}")
    if not bandwidth > 0:
        raise ValueError(f"bandwidth must be > 0 (map pixels), got {bandwidth}")
    flat = error_map.reshape(-1, h * w)
    weights, index = flat.topk(n_top, dim=-1)  # I(j) and P_j, eq. 5
    points = torch.stack([index % w, index // w], dim=-1).to(flat.dtype)
    if squared_norm:
        density = _separable_density(flat, weights, index, h, w, bandwidth)
    else:
        dist = torch.cdist(points, points) / bandwidth
        # far pairs are clamped at exp(-80) ~ 1e-35 instead of underflowing through
        # denormals (20x slower on CPU); their share of p(i) is negligible either way
        kernel = torch.exp((-0.5 * dist).clamp_(min=-80.0)) / (2 * math.pi)
        density = (kernel @ weights.unsqueeze(-1)).squeeze(-1)
    density = density / n_top  # p(i), eq. 5
    best = density.argmax(dim=-1)  # k, eq. 6
    chosen = points.gather(1, best[:, None, None].expand(-1, 1, 2)).squeeze(1)
    if refine_steps:  # mean shift from P_k (not part of eq. 6)
        # homogeneous points (x, y, 1): one bmm gives sum w x, sum w y and sum w
        homogeneous = torch.cat([points, torch.ones_like(points[..., :1])], dim=-1)
        scale = -0.5 / refine_bandwidth**2
        for _ in range(refine_steps):
            diff = points - chosen.unsqueeze(1)
            # P_k itself has w > 0; far points are clamped off the denormals
            vote = torch.linalg.vecdot(diff, diff).mul_(scale).clamp_(min=-80.0).exp_()
            sums = torch.bmm(vote.mul_(weights).unsqueeze(1), homogeneous).squeeze(1)
            # an all-zero map (nothing above the background floor) has no votes:
            # keep P_k instead of dividing 0 by 0
            total = sums[:, 2:]
            chosen = torch.where(
                total > 0, sums[:, :2] / total.clamp(min=1e-30), chosen
            )
    return (chosen + 0.5).reshape(*lead, 2)


def _gaussian_matrix(n: int, bandwidth: float, dtype, device) -> torch.Tensor:
    """(n, n) matrix G[a, b] = exp(-0.5 (a - b)^2 / h^2), entries below 1e-12 set to
    0 (they would otherwise underflow into denormals, 20x slower on CPU)."""
    key = (n, float(bandwidth), dtype, device)
    matrix = _GAUSSIAN_MATRICES.get(key)
    if matrix is None:
        grid = torch.arange(n, dtype=torch.float64)
        d2 = (grid[:, None] - grid[None, :]).square() / bandwidth**2
        matrix = torch.exp(-0.5 * d2)
        matrix[matrix < 1e-12] = 0.0
        matrix = matrix.to(dtype=dtype, device=device)
        _GAUSSIAN_MATRICES[key] = matrix
    return matrix


_GAUSSIAN_MATRICES: dict = {}


def _separable_density(
    flat: torch.Tensor,
    weights: torch.Tensor,
    index: torch.Tensor,
    h: int,
    w: int,
    bandwidth: float,
) -> torch.Tensor:
    """Eq. 5's sum_j I(j) K(P_i - P_j) at the N points, K the Gaussian, by separability.

    K(P_i - P_j) = g(x_i - x_j) g(y_i - y_j), so with the sparse image S holding I(j)
    at P_j (zero elsewhere), the sums at every pixel are G_rows S G_cols: two small
    matmuls instead of the N x N pairwise kernel (4x faster at N = 150, same values up
    to float rounding and the 1e-12 cut of the kernel's tails). Times 1/(2 pi).
    """
    sparse = torch.zeros_like(flat).scatter_(1, index, weights).view(-1, h, w)
    g_rows = _gaussian_matrix(h, bandwidth, flat.dtype, flat.device)
    g_cols = (
        g_rows if h == w else _gaussian_matrix(w, bandwidth, flat.dtype, flat.device)
    )
    smoothed = torch.matmul(torch.matmul(g_rows, sparse), g_cols)
    return smoothed.view(-1, h * w).gather(1, index) / (2 * math.pi)
