"""``AnomalyDetection``: the object from the autoencoder's error (Fig. 4, eqs. 5-6).

Per camera: I_hat = A_psi(I_gray); error map |I - I_hat|; the N = 150 pixels of
largest error P_j with weights I(j) = their error values; the kernel density

    p(i) = 1/N sum_j I(j) K(P_i - P_j),  K(D) = exp(-0.5 ||D||^2 / h^2) / (2 pi)  (5)

and the detection P_O = P_k, k = argmax_i p(i) (eq. 6). Weighting by the error (not by
the image brightness) matters: bright floor and table areas would outweigh dark
objects. Positions are in pixels of the gray map with h = 1 map pixel (the paper's
unit variance; 4 px of the 200 x 200 frame). Eq. 5 prints the unsquared norm
exp(-0.5 ||D||); ``squared_norm=False`` reproduces that literal reading (a Laplace-like
kernel), the default ``True`` is the Gaussian the text names.

Beyond eq. 6 (a parameter; ``refine_steps=0`` is the paper's bare argmax): the
transform refines P_k by a few mean-shift steps over the same weighted points, a
sub-pixel position instead of the argmax cell's centre. Both cameras' autoencoders
run in one batched call (``StackedAutoencoders``) when they share a config. See
docs/reward.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Composite, Unbounded

from fixrl import keys
from fixrl.envs.simulator import FULL_IMAGE_SIZE
from fixrl.models.stacked import StackedAutoencoders
from fixrl.transforms._observation import ObservationTransform

N_TOP = 150  # N of eq. 6
REFINE_STEPS = 3  # mean-shift steps after the argmax (0: eq. 6 literally)
REFINE_BANDWIDTH = 3.0  # their kernel sd, gray-map pixels
STACKED_MAX_BATCH = 16  # per-camera batch up to which the stacked forward is used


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
            chosen = sums[:, :2] / sums[:, 2:]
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


class AnomalyDetection(ObservationTransform):
    """Writes each camera's detected object position P_O^c in the full-frame pixels.

    Args:
        autoencoders: (left, right) pretrained ``TiedAutoencoder`` s (registered
            submodules: they appear in ``state_dict``); used in eval mode, no grad.

    Keyword Args:
        in_keys: gray images (..., 1, S, S), default ``(GRAY_LEFT, GRAY_RIGHT)``.
        out_keys: detections (..., 2) as (u, v), default
            ``(DETECTION_LEFT, DETECTION_RIGHT)``.
        n_top: N, the number of largest-error pixels (150).
        bandwidth: kernel standard deviation in gray-map pixels (1.0, unit variance).
        squared_norm: Gaussian ``exp(-0.5 d^2)`` (True) or eq. 5 literally
            ``exp(-0.5 d)`` (False).
        frame_size: side of the frame the detections are written in (200).
        error_map_keys: if given, also write the error maps |I - I_hat| (..., S, S)
            there (e.g. ``(ERROR_MAP_LEFT, ERROR_MAP_RIGHT)``), for figures.
        refine_steps: mean-shift steps from the argmax P_k (``kde_detect``), a
            sub-pixel refinement beyond eq. 6; 0 is the paper's bare argmax.
        refine_bandwidth: sd of the refinement's Gaussian, gray-map pixels.
        stacked: run all cameras' autoencoders in one batched call
            (``StackedAutoencoders``) when they share a config and every camera's
            image is there, for batches of at most ``STACKED_MAX_BATCH`` per
            camera; same outputs as the per-camera calls up to float rounding.
    """

    def __init__(
        self,
        autoencoders: Sequence[nn.Module],
        *,
        in_keys: Sequence = (keys.GRAY_LEFT, keys.GRAY_RIGHT),
        out_keys: Sequence = (keys.DETECTION_LEFT, keys.DETECTION_RIGHT),
        n_top: int = N_TOP,
        bandwidth: float = 1.0,
        squared_norm: bool = True,
        frame_size: int = FULL_IMAGE_SIZE,
        error_map_keys: Sequence | None = None,
        refine_steps: int = REFINE_STEPS,
        refine_bandwidth: float = REFINE_BANDWIDTH,
        stacked: bool = True,
    ):
        if not len(autoencoders) == len(in_keys) == len(out_keys):
            raise ValueError(
                f"need one autoencoder per in_key/out_key, got "
                f"{len(autoencoders)}, {in_keys}, {out_keys}"
            )
        if error_map_keys is not None and len(error_map_keys) != len(in_keys):
            raise ValueError(
                f"error_map_keys {error_map_keys} must match in_keys {in_keys}"
            )
        if n_top < 1 or bandwidth <= 0 or refine_steps < 0 or refine_bandwidth <= 0:
            raise ValueError(
                f"need n_top >= 1, bandwidth > 0, refine_steps >= 0 and "
                f"refine_bandwidth > 0, got {n_top}, {bandwidth}, {refine_steps}, "
                f"{refine_bandwidth}"
            )
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self.autoencoders = nn.ModuleList(autoencoders).eval().requires_grad_(False)
        self.n_top, self.bandwidth, self.squared_norm = n_top, bandwidth, squared_norm
        self.frame_size = frame_size
        self.error_map_keys = list(error_map_keys) if error_map_keys else None
        self.refine_steps, self.refine_bandwidth = refine_steps, refine_bandwidth
        configs = {getattr(ae, "config", None) for ae in self.autoencoders}
        same = len(configs) == 1 and None not in configs
        self._stacked = (
            StackedAutoencoders(list(self.autoencoders)) if stacked and same else None
        )

    @classmethod
    def from_pretrained(
        cls, scene_hash: str, cache: str | None = None, **kwargs
    ) -> AnomalyDetection:
        """Load the cached autoencoders of a scene (``python -m fixrl.pretrain``)."""
        from fixrl.pretrain.train import load_autoencoders  # no import cycle at load

        return cls(load_autoencoders(scene_hash, cache), **kwargs)

    def train(self, mode: bool = True) -> AnomalyDetection:
        # the autoencoders are frozen background models: keep them in eval mode
        super().train(mode)
        self.autoencoders.eval()
        return self

    @torch.no_grad()
    def error_map(self, gray: torch.Tensor, camera: int) -> torch.Tensor:
        """(..., 1, S, S) gray -> (..., S, S) error map |I - A_psi(I)| (Fig. 4)."""
        return (gray - self.autoencoders[camera](gray)).abs().squeeze(-3)

    @torch.no_grad()
    def locate(self, error: torch.Tensor) -> torch.Tensor:
        """(..., S, S) error maps -> (..., 2) full-frame detections (eqs. 5-6)."""
        position = kde_detect(
            error,
            n_top=self.n_top,
            bandwidth=self.bandwidth,
            squared_norm=self.squared_norm,
            refine_steps=self.refine_steps,
            refine_bandwidth=self.refine_bandwidth,
        )
        return position * (self.frame_size / error.shape[-1])

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        errors = {}
        for c, in_key in enumerate(self.in_keys):
            gray = next_tensordict.get(in_key, None)
            if gray is None:
                if self.missing_tolerance:
                    continue
                raise KeyError(
                    f"{in_key!r} not found: put DownsampleGray before AnomalyDetection"
                )
            errors[c] = gray
        if not errors:
            return next_tensordict
        grays = list(errors.values())
        if (
            self._stacked is not None
            and len(errors) == len(self.autoencoders)
            and grays[0][..., 0, 0, 0].numel() <= STACKED_MAX_BATCH
            and all(g.shape == grays[0].shape for g in grays)
        ):
            gray = torch.stack(grays)
            with torch.no_grad():
                error = (gray - self._stacked(gray)).abs_().squeeze(-3)
        else:
            error = torch.stack([self.error_map(g, c) for c, g in errors.items()])
        # one KDE call for all cameras (half the per-call overhead at batch 1)
        positions = self.locate(error).unbind(0)
        errors = dict(zip(errors, error.unbind(0), strict=True))
        for (c, error), position in zip(errors.items(), positions, strict=True):
            next_tensordict.set(self.out_keys[c], position)
            if self.error_map_keys:
                next_tensordict.set(self.error_map_keys[c], error)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for c, (in_key, out_key) in enumerate(
            zip(self.in_keys, self.out_keys, strict=True)
        ):
            spec = observation_spec[in_key]
            lead = spec.shape[:-3]
            observation_spec[out_key] = Unbounded(
                (*lead, 2), dtype=torch.float32, device=spec.device
            )
            if self.error_map_keys:
                observation_spec[self.error_map_keys[c]] = Unbounded(
                    (*lead, *spec.shape[-2:]), dtype=torch.float32, device=spec.device
                )
        return observation_spec
