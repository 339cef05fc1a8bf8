"""A keypoint trunk (beyond the paper): image positions as features, per camera.

Fixation needs where the object is in each image, to the pixel. A flattened stride-2
convolution stack gives that position only implicitly; a spatial softmax (Levine et
al. 2016; Finn et al. 2016, deep spatial autoencoders) turns each feature map into the
expected (x, y) of its activation, a coordinate the heads read directly. Each camera's
image goes through the same convolutions (shared weights), so the left and right
keypoints are the same features of the two images: their difference is the
disparity, their offsets from 0 the fixation errors.
"""

from __future__ import annotations

import torch
from torch import nn


class SpatialSoftmax(nn.Module):
    """(B, C, H, W) feature maps -> (B, 2C) expected (x, y) of each map, in [-1, 1].

    softmax over the H x W positions of each channel, with a learned temperature,
    then the mean of the pixel-centre coordinates under it (x: columns, y: rows).
    """

    def __init__(self, temperature: float = 1.0):
        super().__init__()
        if temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        self.log_temperature = nn.Parameter(torch.tensor(float(temperature)).log())

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        b, c, h, w = maps.shape
        weights = torch.softmax(
            maps.reshape(b, c, h * w) / self.log_temperature.exp(), dim=-1
        ).reshape(b, c, h, w)
        ys = torch.linspace(-1.0, 1.0, h, device=maps.device, dtype=maps.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=maps.device, dtype=maps.dtype)
        x = (weights.sum(dim=2) * xs).sum(dim=-1)  # (B, C)
        y = (weights.sum(dim=3) * ys).sum(dim=-1)
        return torch.stack([x, y], dim=-1).reshape(b, 2 * c)


class KeypointTrunk(nn.Module):
    """Per camera: a stride-2 then stride-1 convolutions, a spatial softmax; the two
    cameras' keypoints joined: (B, 4K) for K keypoints (the last channel count).

    Same interface as ``ConvTrunk``: ``forward(left, right)``, ``out_features``.
    """

    def __init__(self, cfg):
        super().__init__()
        layers, c_in = [], cfg.in_channels // 2  # one camera's channels
        for i, c_out in enumerate(cfg.channels):
            kernel, stride = (5, 2) if i == 0 else (3, 1)
            layers.append(nn.Conv2d(c_in, c_out, kernel, stride, padding=kernel // 2))
            if cfg.batch_norm == "all":
                layers.append(nn.BatchNorm2d(c_out))
            if i < len(cfg.channels) - 1:  # the keypoint maps stay linear
                layers.append(nn.ReLU())
            c_in = c_out
        self.net = nn.Sequential(*layers)
        self.keypoints = SpatialSoftmax()
        self.out_features = 4 * cfg.channels[-1]

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        batch = left.shape[:-3]
        flat = [x.reshape(-1, *x.shape[-3:]) for x in (left, right)]
        both = torch.cat(flat)
        points = self.keypoints(self.net(both))  # (2B, 2K)
        n = points.shape[0] // 2
        return torch.cat([points[:n], points[n:]], dim=-1).reshape(*batch, -1)
