"""The empty scene's own reconstruction error at the current pose: a per-pose floor.

Beyond the paper. The autoencoder reconstructs the empty table well but not perfectly:
sharp table edges, legs, floor squares and the wall's edge keep errors as large as a
small object's, and they win the KDE of eqs. 5-6 when the object differs little from
the table (``docs/reward.md``). Those errors are a property of the *background at that
pose*, so they can be measured once: pretraining runs each camera's autoencoder over
its whole database of empty-table views (the per-camera (pan, tilt) grid, SII-C1a)
and stores the error maps. At run time ``BackgroundErrors.floor`` looks up the views
at the grid poses around the camera's joints (its pan and the tilt: proprioception,
no calibration), takes their pixelwise maximum over the 2 x 2 neighbouring grid poses
and dilates it by one map pixel (the background moves by less than that between grid
poses), and ``AnomalyDetection`` detects on the residual max(E - floor, 0): what the
empty scene does not explain.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

FILE = "background_errors.npz"


class BackgroundErrors(nn.Module):
    """Per-camera empty-scene error maps on the (pan, tilt) grid, as non-persistent
    buffers (they are rebuilt from the cache, not saved in checkpoints).

    Args:
        maps: per camera, uint8 (n_pan, n_tilt, S, S), error x 255 clipped at 1.
        pans: per camera, the (n_pan,) grid of its pan joint (rad).
        tilt: the (n_tilt,) grid of the shared tilt (rad).
    """

    def __init__(self, maps, pans, tilt):
        super().__init__()
        if len(maps) != len(pans):
            raise ValueError(f"need one pan grid per camera, got {len(pans)}")
        for c, (m, p) in enumerate(zip(maps, pans, strict=True)):
            m = torch.as_tensor(np.asarray(m))
            if m.dtype != torch.uint8 or m.shape[:2] != (len(p), len(tilt)):
                raise ValueError(
                    f"camera {c}: maps must be uint8 (n_pan, n_tilt, S, S) = "
                    f"({len(p)}, {len(tilt)}, S, S), got {m.dtype} {tuple(m.shape)}"
                )
            self.register_buffer(f"maps_{c}", m, persistent=False)
            self.register_buffer(
                f"pan_{c}", torch.as_tensor(p, dtype=torch.float32), persistent=False
            )
        self.register_buffer(
            "tilt", torch.as_tensor(tilt, dtype=torch.float32), persistent=False
        )
        self.n_cameras = len(maps)

    @classmethod
    def load(cls, folder: str | Path) -> BackgroundErrors:
        path = Path(folder) / FILE
        with np.load(path) as data:
            n = sum(k.startswith("maps_") for k in data.files)
            return cls(
                [data[f"maps_{c}"] for c in range(n)],
                [data[f"pan_{c}"] for c in range(n)],
                data["tilt"],
            )

    def save(self, folder: str | Path) -> Path:
        path = Path(folder) / FILE
        arrays = {"tilt": self.tilt.numpy()}
        for c in range(self.n_cameras):
            arrays[f"maps_{c}"] = getattr(self, f"maps_{c}").numpy()
            arrays[f"pan_{c}"] = getattr(self, f"pan_{c}").numpy()
        np.savez(path, **arrays)
        return path

    def floor(self, camera: int, pan: torch.Tensor, tilt: torch.Tensor) -> torch.Tensor:
        """(...,) joints -> (..., S, S) float floor: the max over the 2 x 2 grid poses
        around (pan, tilt), dilated by one map pixel."""
        maps = getattr(self, f"maps_{camera}")
        i0, i1 = _neighbours(getattr(self, f"pan_{camera}"), pan)
        j0, j1 = _neighbours(self.tilt, tilt)
        views = torch.stack([maps[i0, j0], maps[i0, j1], maps[i1, j0], maps[i1, j1]])
        return dilate3(views.amax(0)).float().div_(255.0)  # (..., S, S)

    def view(self, camera: int, pan: torch.Tensor, tilt: torch.Tensor) -> torch.Tensor:
        """(...,) joints -> (..., S, S) float: the empty scene's error map at the
        nearest grid pose, as pretraining measured it (no max, no dilation)."""
        i, j = self.nearest_pose(camera, pan, tilt)
        return getattr(self, f"maps_{camera}")[i, j].float().div_(255.0)

    def nearest_pose(
        self, camera: int, pan: torch.Tensor, tilt: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(...,) joints -> the (pan, tilt) indices of the nearest grid pose."""
        pans = getattr(self, f"pan_{camera}")
        return _nearest(pans, pan), _nearest(self.tilt, tilt)


def dilate3(maps: torch.Tensor) -> torch.Tensor:
    """(..., H, W) non-negative maps -> the max over each pixel's 3 x 3
    neighbourhood (a 3 x 3 max pool, stride 1, by shifted maxima: on the uint8
    maps, 3x faster than ``F.max_pool2d`` on their floats and the same values)."""
    padded = F.pad(maps, (1, 1, 1, 1))  # 0 <= any value: no effect on a max
    rows = torch.maximum(padded[..., :-2], padded[..., 1:-1])
    rows = torch.maximum(rows, padded[..., 2:])
    out = torch.maximum(rows[..., :-2, :], rows[..., 1:-1, :])
    return torch.maximum(out, rows[..., 2:, :])


def _nearest(grid: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """Index of the grid point nearest ``value`` (clamped)."""
    return _grid_position(grid, value).round().long()


def _grid_position(grid: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """``value`` in units of the uniform grid's points, clamped to its ends."""
    n = len(grid)
    step = (grid[-1] - grid[0]) / max(n - 1, 1)
    return ((value.float() - grid[0]) / step).clamp(0, n - 1)


def _neighbours(grid: torch.Tensor, value: torch.Tensor):
    """Indices of the grid points just below and above ``value`` (clamped)."""
    low = _grid_position(grid, value).floor().long()
    return low, (low + 1).clamp(max=len(grid) - 1)
