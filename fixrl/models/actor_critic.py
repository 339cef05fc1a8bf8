"""Policy pi(I_l, I_r, q) -> Delta q and critic Q(I_l, I_r, q, a) (Fig. 3).

Fig. 3 of the paper is not reproduced in its text; this design follows its caption
and SIII-B: a convolutional trunk with batch normalization over the two camera
images, the camera coordinates q (and, for Q, the action a) joined after the trunk,
then fully connected layers. The two 50 x 50 grayscale images are stacked as the two
channels of one input, so that the first layer sees the stereo disparity directly.
Sizes were chosen to keep a DDPG update at N_b = 16 cheap on 2 CPU cores
(``benchmarks/bench_train.py``).

``NetConfig.batch_norm`` defaults to the paper's BatchNorm everywhere; the learner's
recipe turns it off (``--batch-norm none``) and lets pi read Q's trunk
(``FixationActor(trunk=critic.trunk)``): at N_b = 16 the train/eval mismatch of
BatchNorm stalled the greedy policy short of the object (docs/learner.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import torch
from torch import nn

from fixrl.constants import GRAY_SIZE
from fixrl.models.inverting_gradients import InvertingGradients
from fixrl.models.keypoints import KeypointTrunk

BatchNormPlacement = Literal["all", "head", "none"]
BATCH_NORM_CHOICES: tuple[str, ...] = get_args(BatchNormPlacement)
TrunkKind = Literal["conv", "keypoints"]
TRUNK_CHOICES: tuple[str, ...] = get_args(TrunkKind)


@dataclass(frozen=True)
class NetConfig:
    """Widths of the actor and critic networks."""

    image_size: int = GRAY_SIZE
    """Side of the (grayscale) network input images."""
    in_channels: int = 2
    """Channels of the stacked stereo input: 2 for gray (left, right), 6 for RGB."""
    channels: tuple[int, ...] = (8, 16, 16)
    """Output channels of the stride-2 convolutions of the trunk."""
    hidden: int = 128
    """Width of the fully connected layers after the trunk."""
    batch_norm: str = "all"
    """Where BatchNorm goes: 'all' (after each convolution and the heads' first
    layer), 'head' (the heads' first layer only) or 'none'."""
    trunk: str = "conv"
    """'conv': stride-2 convolutions, flattened (``ConvTrunk``); 'keypoints': per
    camera, convolutions and a spatial softmax (``KeypointTrunk``, beyond the
    paper)."""
    normalize: bool = False
    """Beyond the paper: standardise each camera's image (zero mean, unit variance
    over its pixels) before the trunk, so that pi and Q do not see a global change
    of brightness or contrast (``StandardizedTrunk``)."""

    def __post_init__(self):
        if self.trunk not in TRUNK_CHOICES:
            raise ValueError(
                f"trunk must be one of {TRUNK_CHOICES}, got {self.trunk!r}"
            )
        if self.batch_norm not in BATCH_NORM_CHOICES:
            raise ValueError(
                f"batch_norm must be one of {BATCH_NORM_CHOICES}, got "
                f"{self.batch_norm!r}"
            )


class ConvTrunk(nn.Module):
    """Stride-2 conv + BatchNorm + ReLU blocks, flattened (SIII-B: batch norm)."""

    def __init__(self, cfg: NetConfig):
        super().__init__()
        layers, c_in = [], cfg.in_channels
        for i, c_out in enumerate(cfg.channels):
            kernel = 5 if i == 0 else 3
            layers.append(nn.Conv2d(c_in, c_out, kernel, stride=2, padding=kernel // 2))
            if cfg.batch_norm == "all":
                layers.append(nn.BatchNorm2d(c_out))
            layers.append(nn.ReLU())
            c_in = c_out
        self.net = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            dummy = torch.zeros(2, cfg.in_channels, cfg.image_size, cfg.image_size)
            self.out_features = self.net(dummy).shape[-1]

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        x = torch.cat([left, right], dim=-3)
        batch = x.shape[:-3]
        return self.net(x.reshape(-1, *x.shape[-3:])).reshape(*batch, -1)


def standardize(image: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """(..., C, H, W) images, each standardised over its own C x H x W values:
    (I - mean) / sqrt(var + eps). Invariant to I -> a I + b for a > 0 (up to eps).

    The variance is the mean of the centred squares, two passes by hand: torch's
    ``var`` over three dims costs 7x more here (480 against 70 us for 32 stereo
    halves of 50 x 50 on one core), about an eighth of an N_b = 32 update."""
    dims = (-3, -2, -1)
    centred = image - image.mean(dim=dims, keepdim=True)
    var = centred.square().mean(dim=dims, keepdim=True)
    return centred * torch.rsqrt(var + eps)


class StandardizedTrunk(nn.Module):
    """A trunk whose two camera images are first standardised one by one
    (``standardize``; ``NetConfig.normalize``, beyond the paper): a light that
    dims or brightens the whole scene leaves pi's and Q's input unchanged."""

    def __init__(self, trunk: nn.Module):
        super().__init__()
        self.inner = trunk
        self.out_features = trunk.out_features

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return self.inner(standardize(left), standardize(right))


def make_trunk(cfg: NetConfig) -> nn.Module:
    """The trunk of ``cfg.trunk``: ``ConvTrunk`` or ``KeypointTrunk``, standardised
    inputs first when ``cfg.normalize``."""
    trunk = KeypointTrunk(cfg) if cfg.trunk == "keypoints" else ConvTrunk(cfg)
    return StandardizedTrunk(trunk) if cfg.normalize else trunk


def mlp_head(
    in_features: int, hidden: int, out_features: int, batch_norm: bool = True
) -> nn.Sequential:
    """Linear (+ BatchNorm) + ReLU, Linear + ReLU, Linear: the layers after the
    trunk."""
    return nn.Sequential(
        nn.Linear(in_features, hidden),
        nn.BatchNorm1d(hidden) if batch_norm else nn.Identity(),
        nn.ReLU(),
        nn.Linear(hidden, hidden),
        nn.ReLU(),
        nn.Linear(hidden, out_features),
    )


class FixationActor(nn.Module):
    """Deterministic policy: Delta q = bound * W h(I_left, I_right, q).

    The output is *not* squashed by tanh (saturating, see docs/learner.md): actions
    are kept within [-bound, bound] by the inverting-gradients layer of [16].
    """

    def __init__(
        self,
        bound: float,
        cfg: NetConfig | None = None,
        n_joints: int = 3,
        *,
        trunk: ConvTrunk | None = None,
    ):
        super().__init__()
        cfg = cfg or NetConfig()
        self.bound = bound
        # a given trunk (the critic's) is shared and read with its gradient stopped
        self.shared_trunk = trunk is not None
        self.trunk = trunk if trunk is not None else make_trunk(cfg)
        self.head = mlp_head(
            self.trunk.out_features + n_joints,
            cfg.hidden,
            n_joints,
            cfg.batch_norm != "none",
        )
        # start near "do nothing": small last layer
        nn.init.uniform_(self.head[-1].weight, -3e-3, 3e-3)
        nn.init.zeros_(self.head[-1].bias)
        self.invert = InvertingGradients(-bound, bound)

    def forward(self, left: torch.Tensor, right: torch.Tensor, joints: torch.Tensor):
        batch = joints.shape[:-1]
        features = self.trunk(left, right).reshape(-1, self.trunk.out_features)
        return self.act(features, joints.reshape(-1, joints.shape[-1])).reshape(
            *batch, -1
        )

    def act(self, features: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        """(B, F) trunk features, (B, 3) joints -> (B, 3) actions: the layers after
        the trunk (a shared trunk's features enter with their gradient stopped)."""
        if self.shared_trunk:
            features = features.detach()
        action = self.bound * self.head(torch.cat([features, joints], dim=-1))
        return self.invert(action)


class FixationCritic(nn.Module):
    """Q(I_left, I_right, q, a): the trunk's features joined with q and a.

    ``twin=True`` (beyond the paper, TD3's clipped double Q) adds a second head,
    ``head2``, on the same trunk: ``values`` gives both heads' Q, ``value`` and
    ``forward`` the first one's."""

    def __init__(
        self,
        bound: float,
        cfg: NetConfig | None = None,
        n_joints: int = 3,
        *,
        twin: bool = False,
    ):
        super().__init__()
        cfg = cfg or NetConfig()
        self.bound = bound
        self.trunk = make_trunk(cfg)
        width = self.trunk.out_features + 2 * n_joints
        batch_norm = cfg.batch_norm != "none"
        self.head = mlp_head(width, cfg.hidden, 1, batch_norm)
        self.head2 = mlp_head(width, cfg.hidden, 1, batch_norm) if twin else None
        self.n_heads = 2 if twin else 1

    def forward(self, left, right, joints, action):
        batch = joints.shape[:-1]
        features = self.trunk(left, right).reshape(-1, self.trunk.out_features)
        value = self.value(
            features,
            joints.reshape(-1, joints.shape[-1]),
            action.reshape(-1, action.shape[-1]),
        )
        return value.reshape(*batch, 1)

    def head_input(self, features, joints, action) -> torch.Tensor:
        """(B, F), (B, 3), (B, 3) -> the head's (B, F + 6) input; actions rescaled
        to [-1, 1] so that they weigh like the other inputs."""
        return torch.cat([features, joints, action / self.bound], dim=-1)

    def value(self, features, joints, action) -> torch.Tensor:
        """(B, F) trunk features, (B, 3) joints, (B, 3) actions -> (B, 1) Q."""
        return self.head(self.head_input(features, joints, action))

    def values(self, features, joints, action) -> torch.Tensor:
        """As ``value``, every head's Q: (B, n_heads)."""
        x = self.head_input(features, joints, action)
        heads = (self.head,) if self.head2 is None else (self.head, self.head2)
        return torch.cat([head(x) for head in heads], dim=-1)
