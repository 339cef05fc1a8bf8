"""Inverting gradients (Hausknecht & Stone, 2016; the paper's [16], SII-A3).

Bounds the actions of a deterministic policy without a saturating squashing
function. With p the action, [p_min, p_max] its bounds and dQ/dp the critic's
gradient flowing back into the actor:

    dQ/dp <- dQ/dp * (p_max - p) / (p_max - p_min)   if dQ/dp suggests increasing p
    dQ/dp <- dQ/dp * (p - p_min) / (p_max - p_min)   otherwise

so the gradient shrinks as p approaches a bound and changes sign beyond it.
TorchRL has no such piece; here it is an identity layer whose backward pass
rescales the incoming gradient. The actor *loss* is -Q, so the gradient that
arrives is g = -dQ/dp: "increasing p" is g < 0.
"""

from __future__ import annotations

import torch
from torch import nn


def inverting_gradient_scale(
    action: torch.Tensor, grad: torch.Tensor, low: float, high: float
) -> torch.Tensor:
    """The inverted gradient of a *loss* (g = -dQ/dp) w.r.t. the action."""
    width = high - low
    increase = grad < 0  # descending the loss increases p
    scale = torch.where(increase, (high - action) / width, (action - low) / width)
    return grad * scale


class _InvertGradientFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx, action, low, high):
        ctx.save_for_backward(action)
        ctx.bounds = (low, high)
        return action.view_as(action)

    @staticmethod
    def backward(ctx, grad):
        (action,) = ctx.saved_tensors
        return inverting_gradient_scale(action, grad, *ctx.bounds), None, None


class InvertingGradients(nn.Module):
    """Identity in the forward pass; inverting-gradients rescaling in the backward."""

    def __init__(self, low: float, high: float):
        super().__init__()
        if not high > low:
            raise ValueError(
                f"InvertingGradients needs high > low, got [{low}, {high}]"
            )
        self.low, self.high = float(low), float(high)

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        return _InvertGradientFn.apply(action, self.low, self.high)

    def extra_repr(self) -> str:
        return f"low={self.low}, high={self.high}"
