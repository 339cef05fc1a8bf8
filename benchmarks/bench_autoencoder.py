"""Where the colour detector's autoencoder time goes, at the env-step batch (one image
per camera, both cameras in one ``StackedAutoencoders`` call).

    python benchmarks/bench_autoencoder.py [--repeats 21] [--steps 500] [--threads 1]
        [--detector-input rgb] [--hidden 256] [--out FILE.json]

Times, alternating within one process: the whole stacked forward; the same forward
stopped before the decoder's output layer (``fc_out``, hidden -> C x S x S); and
``fc_out`` alone, called again and again on one input, so that its weights stay in
the CPU's caches; and that ``fc_out`` product with bf16 weights and input (issue 24's
lever: half the bytes read, on a CPU with AVX512-BF16 or AMX). The forward's
``fc_out`` share is the difference of the first two.
Prints one JSON line with each median (ms), the fully connected weights' bytes per
step and the rate at which the forward reads them (GB/s): a layer that reads
more bytes than the caches keep between steps is bound by memory bandwidth, not by
arithmetic. Randomly initialised autoencoders of the default size, or of another
``--hidden`` width (the cost does not depend on the weights).
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F

from fixrl.cli import parse
from fixrl.models import TiedAutoencoder
from fixrl.models.autoencoder import AutoencoderConfig
from fixrl.models.stacked import StackedAutoencoders, onednn
from fixrl.options import PositiveInt
from fixrl.transforms.grayscale import CHANNELS, DetectorInput


@dataclass(frozen=True)
class Options:
    """The command line of ``benchmarks/bench_autoencoder.py``."""

    repeats: PositiveInt = 21
    """Repeats of each measurement (medians)."""
    steps: PositiveInt = 500
    """Calls per repeat."""
    threads: PositiveInt = 1
    """torch threads."""
    detector_input: DetectorInput = "rgb"
    """The autoencoders' input: 'gray' or 'rgb'."""
    hidden: PositiveInt = AutoencoderConfig().hidden
    """Width of the autoencoders' hidden layers (``AutoencoderConfig.hidden``)."""
    out: str = ""
    """Also write the JSON line to this file ('': none)."""


def _hidden(stack: StackedAutoencoders, x: torch.Tensor) -> torch.Tensor:
    """The stacked forward up to the decoder's hidden layer (before ``fc_out``)."""
    w, n, k, s = stack.stacked, len(stack.members), stack.config.channels, x.shape[-1]
    ch = stack.config.conv_channels
    h = F.conv2d(
        x.reshape(1, n * k, s, s),
        w["conv.weight"].reshape(n * ch, k, 5, 5),
        w["conv.bias"].reshape(n * ch),
        stride=2,
        padding=2,
        groups=n,
    )
    h = F.relu(h).reshape(1, n, -1).transpose(0, 1)
    h = F.relu(torch.baddbmm(w["fc_in.bias"].unsqueeze(1), h, w["fc_in.weight"]))
    z = torch.baddbmm(w["code_bias"].unsqueeze(1), h, w["tied_weight"])
    tied = w["tied_weight"].transpose(1, 2)
    return F.relu(torch.baddbmm(w["hidden_bias"].unsqueeze(1), z, tied))


def main() -> None:
    a = parse(Options, description=__doc__)
    torch.set_num_threads(a.threads)
    torch.backends.mkldnn.enabled = False  # as the stacked forward does at batch 1
    channels = CHANNELS[a.detector_input]
    stack = StackedAutoencoders(
        [TiedAutoencoder(channels=channels, hidden=a.hidden) for _ in range(2)]
    )
    s = stack.config.image_size
    x = torch.rand(2, 1, channels, s, s, generator=torch.Generator().manual_seed(0))
    hidden = _hidden(stack, x[:, 0])
    w = stack.stacked
    bf16 = {
        "bias": w["fc_out.bias"].bfloat16(),
        "hidden": hidden.bfloat16(),
        "weight": w["fc_out.weight"].bfloat16(),
    }

    def fc_out_bf16():
        # PyTorch's bf16 products on CPU run through oneDNN (the fp32 ones through
        # MKL, whatever the flag); off, they fall back to a kernel 13x slower
        with onednn(True):
            return torch.baddbmm(
                bf16["bias"].unsqueeze(1), bf16["hidden"], bf16["weight"]
            )

    ways = {
        "forward": lambda: stack(x),
        "forward_before_fc_out": lambda: _hidden(stack, x[:, 0]),
        "fc_out_alone": lambda: torch.baddbmm(
            w["fc_out.bias"].unsqueeze(1), hidden, w["fc_out.weight"]
        ),
        "fc_out_alone_bf16": fc_out_bf16,
    }
    with torch.no_grad():
        times: dict[str, list[float]] = {name: [] for name in ways}
        for r in range(a.repeats):
            order = list(ways) if r % 2 == 0 else list(ways)[::-1]
            for name in order:
                fn = ways[name]
                start = time.perf_counter()
                for _ in range(a.steps):
                    fn()
                times[name].append((time.perf_counter() - start) / a.steps * 1e3)
    ms = {name: statistics.median(t) for name, t in times.items()}
    fc = ("fc_in.weight", "tied_weight", "fc_out.weight")
    fc_bytes = sum(w[name].numel() * w[name].element_size() for name in fc)
    out_bytes = w["fc_out.weight"].numel() * w["fc_out.weight"].element_size()
    in_situ = ms["forward"] - ms["forward_before_fc_out"]
    line = json.dumps(
        {
            "bench": "stacked_autoencoder_forward",
            "detector_input": a.detector_input,
            "hidden": a.hidden,
            "ms": {k: round(v, 4) for k, v in ms.items()},
            "fc_out_in_forward_ms": round(in_situ, 4),
            "fc_weight_mb_per_step": round(fc_bytes / 1e6, 2),
            "fc_out_weight_mb": round(out_bytes / 1e6, 2),
            "fc_read_gb_per_s_in_forward": round(fc_bytes / ms["forward"] / 1e6, 2),
            "fc_out_gb_per_s_alone": round(out_bytes / ms["fc_out_alone"] / 1e6, 2),
            "fc_out_bf16_over_fp32_alone": round(
                ms["fc_out_alone_bf16"] / ms["fc_out_alone"], 3
            ),
            "threads": a.threads,
            "repeats": a.repeats,
            "steps": a.steps,
        }
    )
    print(line)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(line + "\n")


if __name__ == "__main__":
    main()
