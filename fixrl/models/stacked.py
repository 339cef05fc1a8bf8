"""``StackedAutoencoders``: several same-size ``TiedAutoencoder`` s in one call.

The reward stack runs one autoencoder per camera on every env step; at batch 1 each
forward is a handful of small kernels, so two separate calls pay the per-op overhead
twice. ``StackedAutoencoders`` holds the members' weights stacked along a leading
camera dim and runs them together: one grouped convolution and one batched matmul
(``baddbmm``) per layer. Same arithmetic as the members' own forwards, up to float
rounding (the tests check the outputs agree to 1e-6 and the detections exactly).

No weight is copied per call: the members' parameters are re-pointed at views of the
stacked tensors, so they stay one storage (``load_state_dict`` on a member, which
copies in place, updates the stack too). If a member's parameters are replaced (e.g.
``.to(device)``), the next call notices and re-stacks once.

The fully connected weights are stacked transposed, (C, in, out) and contiguous, and
each member's (out, in) weight is the transposed view of its slice: MKL's batched
product of a single row by the transposed view of an (out, in) weight ran about 3x
slower than by an (in, out) one (fc_out, 256 -> 7500 per camera, 2 cameras, batch 1:
0.9-1.5 against 0.36-0.43 ms on this project's 2-core machine). A member's own
``F.linear`` takes the fast path with this layout too. An optimizer's state loaded
for such a weight must have its layout (``match_layout``): a fused Adam step reads
a parameter and its moments element by element in memory order.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

import torch
import torch.nn.functional as F

from fixrl.models.autoencoder import TiedAutoencoder

ONEDNN_MIN_BATCH = 16  # below: PyTorch's native conv (see StackedAutoencoders)
# stacked as (C, in, out): the weights of the batched products by single rows
TRANSPOSED = ("fc_in.weight", "tied_weight", "fc_out.weight")


@contextlib.contextmanager
def onednn(enabled: bool):
    """Switch oneDNN convolutions on or off for a block (``mkldnn.flags`` would also
    reset the fp32-precision setting and warn about TF32 on every call)."""
    previous = torch.backends.mkldnn.enabled
    torch.backends.mkldnn.enabled = enabled
    try:
        yield
    finally:
        torch.backends.mkldnn.enabled = previous


class StackedAutoencoders:
    """Runs C ``TiedAutoencoder`` s of one config on (C, ..., K, S, S) inputs.

    Not an ``nn.Module``: the members stay registered where they are (e.g. in
    ``AnomalyDetection.autoencoders``), so ``state_dict`` holds each weight once.
    Inference only (use under ``torch.no_grad``).
    """

    def __init__(self, autoencoders: Sequence[TiedAutoencoder]):
        self.members = list(autoencoders)
        if not self.members:
            raise ValueError("need at least one autoencoder")
        configs = {m.config for m in self.members}
        if len(configs) != 1:
            raise ValueError(f"autoencoders differ in config: {configs}")
        self.config = self.members[0].config
        self.names = [n for n, _ in self.members[0].named_parameters()]
        self.stacked: dict[str, torch.Tensor] = {}
        # small batches run on PyTorch's native conv by switching torch's global
        # oneDNN flag around the call; a caller with another thread running convs
        # (``OnlineAdapter``'s overlapped rounds) sets this False, so that thread's
        # choice of kernel, and its rounding, does not depend on when this call runs
        self.switch_onednn = True
        self._link()

    def _params(self, member: TiedAutoencoder) -> dict[str, torch.Tensor]:
        return dict(member.named_parameters())

    def _link(self) -> None:
        """Stack the members' weights and point each member's parameters at its view."""
        params = [self._params(m) for m in self.members]
        for name in self.names:
            if name in TRANSPOSED:  # (C, in, out); each member's view is (out, in)
                stack = torch.stack([p[name].detach().T for p in params]).contiguous()
                views = [stack[c].T for c in range(len(params))]
            else:
                stack = torch.stack([p[name].detach() for p in params])
                views = list(stack)
            self.stacked[name] = stack
            for p, view in zip(params, views, strict=True):
                p[name].data = view
        self._ptrs = self._current_ptrs()

    def _current_ptrs(self) -> list[int]:
        return [p.data_ptr() for m in self.members for p in self._params(m).values()]

    def linked(self) -> bool:
        """Whether the members' parameters are still the views of the stack."""
        return self._current_ptrs() == self._ptrs

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """(C, ..., K, S, S) -> reconstructions, same shape; camera c by member c
        (K = ``config.channels``: 1 gray, 3 colour)."""
        if not self.linked():
            self._link()
        n_cam, s = len(self.members), self.config.image_size
        k = self.config.channels
        if x.shape[0] != n_cam or x.shape[-3:] != (k, s, s):
            raise ValueError(
                f"expected ({n_cam}, ..., {k}, {s}, {s}) inputs, got {tuple(x.shape)}"
            )
        w = self.stacked
        lead = x.shape[1:-3]
        flat = x.reshape(n_cam, -1, k * s, s)  # (C, B, K * S, S)
        batch = flat.shape[1]
        ch = self.config.conv_channels
        # oneDNN's setup costs more than this tiny conv at env batch sizes (measured
        # 130 -> ~60 us); the learner's batch-16 convs keep oneDNN (40 % faster there)
        with (
            onednn(batch >= ONEDNN_MIN_BATCH)
            if self.switch_onednn
            else contextlib.nullcontext()
        ):
            h = F.conv2d(
                # (B, C * K, S, S): camera c's K planes are conv group c
                flat.transpose(0, 1).reshape(batch, n_cam * k, s, s),
                w["conv.weight"].reshape(n_cam * ch, k, 5, 5),
                w["conv.bias"].reshape(n_cam * ch),
                stride=2,
                padding=2,
                groups=n_cam,
            )
        h = F.relu(h).reshape(batch, n_cam, -1).transpose(0, 1)  # (C, B, F)
        h = F.relu(_linear(h, w["fc_in.weight"], w["fc_in.bias"]))
        z = _linear(h, w["tied_weight"], w["code_bias"])
        tied = w["tied_weight"].transpose(1, 2)  # the decoder's (code, hidden) side
        h = F.relu(torch.baddbmm(w["hidden_bias"].unsqueeze(1), z, tied))
        out = torch.sigmoid(_linear(h, w["fc_out.weight"], w["fc_out.bias"]))
        return out.reshape(n_cam, *lead, k, s, s)


def _linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """Batched ``F.linear`` on weights stacked transposed: (C, B, in) x (C, in, out)
    + (C, out) -> (C, B, out)."""
    return torch.baddbmm(bias.unsqueeze(1), x, weight)


def match_layout(optimizer: torch.optim.Optimizer) -> None:
    """Give each state tensor of ``optimizer`` that has its parameter's shape the
    parameter's strides too (a state saved for a contiguous weight, loaded for a
    transposed view of the stack, would otherwise be read in another order)."""
    for param, state in optimizer.state.items():
        for key, value in state.items():
            if (
                isinstance(value, torch.Tensor)
                and value.shape == param.shape
                and value.stride() != param.stride()
            ):
                state[key] = torch.empty_like(param, dtype=value.dtype).copy_(value)
