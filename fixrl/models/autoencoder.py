"""``TiedAutoencoder``: the background model of one camera (Fig. 5, SII-C2).

Encoder = one convolutional layer + two fully connected layers; decoder = two fully
connected layers. The encoder's last layer and the decoder's first layer share one
weight matrix, transposed: a single ``nn.Parameter`` ``tied_weight`` of shape
(code, hidden) is used as W by the encoder and as W.T by the decoder (tied, not
copied), so both sides' gradients accumulate in it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from fixrl.constants import GRAY_SIZE


@dataclass(frozen=True)
class AutoencoderConfig:
    """Sizes of a ``TiedAutoencoder``; the defaults train in minutes on 2 CPU cores."""

    image_size: int = GRAY_SIZE
    """Side of the square input images (50 in the paper)."""
    conv_channels: int = 2
    """Channels of the convolutional layer (5 x 5 kernel, stride 2)."""
    hidden: int = 256
    """Width of the first FC layer of the encoder and of the decoder's hidden layer."""
    code: int = 64
    """Width of the code, the third hidden layer of Fig. 5."""
    channels: int = 1
    """Input channels: 1 for the paper's gray images, 3 for colour (RGB)."""

    def __post_init__(self) -> None:
        for name in ("image_size", "channels", "conv_channels", "hidden", "code"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")

    def to_dict(self) -> dict:
        return asdict(self)


class TiedAutoencoder(nn.Module):
    """Maps (B, C, S, S) images in [0, 1] to their reconstruction in [0, 1].

    C = ``config.channels``: 1 for the paper's gray images, 3 for colour ones (the same
    architecture, one more input and output plane per channel).

    Args:
        config: layer sizes (``AutoencoderConfig``); keyword overrides also accepted.
    """

    def __init__(self, config: AutoencoderConfig | None = None, **overrides):
        super().__init__()
        cfg = config or AutoencoderConfig()
        if overrides:
            cfg = AutoencoderConfig(**{**cfg.to_dict(), **overrides})
        self.config = cfg
        s = cfg.image_size
        self.conv = nn.Conv2d(
            cfg.channels, cfg.conv_channels, kernel_size=5, stride=2, padding=2
        )
        conv_side = (s + 2 * 2 - 5) // 2 + 1
        self.fc_in = nn.Linear(cfg.conv_channels * conv_side * conv_side, cfg.hidden)
        # the tied pair hidden -> code (encoder) and code -> hidden (decoder)
        self.tied_weight = nn.Parameter(torch.empty(cfg.code, cfg.hidden))
        nn.init.kaiming_uniform_(self.tied_weight, a=5**0.5)  # as nn.Linear does
        self.code_bias = nn.Parameter(torch.zeros(cfg.code))
        self.hidden_bias = nn.Parameter(torch.zeros(cfg.hidden))
        self.fc_out = nn.Linear(cfg.hidden, cfg.channels * s * s)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, S, S) -> (B, code)."""
        h = F.relu(self.conv(x)).flatten(1)
        h = F.relu(self.fc_in(h))
        return F.linear(h, self.tied_weight, self.code_bias)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """(B, code) -> (B, C, S, S) in [0, 1]."""
        h = F.relu(F.linear(z, self.tied_weight.t(), self.hidden_bias))
        s, c = self.config.image_size, self.config.channels
        return torch.sigmoid(self.fc_out(h)).view(-1, c, s, s)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Reconstruction I_hat = A_psi(I) (Fig. 4, step 2); any leading batch dims."""
        lead = x.shape[:-3]
        out = self.decode(self.encode(x.reshape(-1, *x.shape[-3:])))
        return out.reshape(*lead, *out.shape[-3:])
