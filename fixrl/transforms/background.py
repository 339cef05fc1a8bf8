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
        self._stack = None  # every camera's maps in one tensor (``floors``)
        self._stack_ptrs: list[int] = []

    def _stacked_maps(self) -> torch.Tensor | None:
        """(C, n_pan, n_tilt, S, S): the cameras' maps as one tensor, whose slices
        the ``maps_<c>`` buffers then are (so an in-place update of one, as the
        adaptive floor makes, is seen by both); None when the cameras' grids differ
        in size. Re-stacked if a buffer was replaced (e.g. moved to a device)."""
        maps = [getattr(self, f"maps_{c}") for c in range(self.n_cameras)]
        stack = self._stack
        if stack is not None and all(
            m.data_ptr() == ptr for m, ptr in zip(maps, self._stack_ptrs, strict=True)
        ):
            return stack
        if len({(m.shape, m.device) for m in maps}) != 1:
            return None
        stack = torch.stack(maps)
        for c in range(self.n_cameras):
            setattr(self, f"maps_{c}", stack[c])
        pans = [getattr(self, f"pan_{c}") for c in range(self.n_cameras)]
        # the grids' first points and steps, as _grid_position computes them
        self._pan_start = torch.stack([p[0] for p in pans])
        self._pan_step = torch.stack(
            [(p[-1] - p[0]) / max(len(p) - 1, 1) for p in pans]
        )
        self._stack, self._stack_ptrs = stack, [m.data_ptr() for m in stack]
        self._cameras = torch.arange(self.n_cameras, device=stack.device)
        return stack

    def floors(self, joints: torch.Tensor) -> torch.Tensor:
        """(..., 3) joints q -> (C, ..., S, S): every camera's ``floor`` (camera c
        at its pan q[c] and the tilt q[2]) in one batched lookup, the same values."""
        stack = self._stacked_maps()
        n = self.n_cameras
        if stack is None or joints.shape[-1] != n + 1:
            return torch.stack(
                [self.floor(c, joints[..., c], joints[..., -1]) for c in range(n)]
            )
        n_pan = stack.shape[1]
        pan = (joints[..., :n].float() - self._pan_start) / self._pan_step
        i0 = pan.clamp_(0, n_pan - 1).floor_().long()  # (..., C)
        i = torch.stack([i0, (i0 + 1).clamp_(max=n_pan - 1)])  # (2, ..., C)
        j = torch.stack(_neighbours(self.tilt, joints[..., n:]))  # (2, ..., 1)
        views = stack[self._cameras, i[:, None], j[None]]  # (2, 2, ..., C, S, S)
        floor = dilate3(views.flatten(0, 1).amax(0)).float().div_(255.0)
        return floor.movedim(-3, 0)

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
