"""``python -m fixrl.pretrain``: render the databases, train both autoencoders.

Examples::

    python -m fixrl.pretrain        # paper settings: 100 x 100 grid, 50 x 50 gray
    python -m fixrl.pretrain --detector-input rgb   # colour autoencoders
    python -m fixrl.pretrain --grid 10 --image-size 64 --gray-size 16 --epochs 2
    python -m fixrl.pretrain --out /tmp/cache  # another cache folder
"""

from __future__ import annotations

import argparse
import json
from dataclasses import fields

from fixrl.models.autoencoder import AutoencoderConfig
from fixrl.pretrain.data import GridSpec
from fixrl.pretrain.train import INPUT_DEFAULTS, PretrainConfig, pretrain
from fixrl.transforms.grayscale import CHANNELS, DETECTOR_INPUTS


def parse_args(argv: list[str] | None = None) -> PretrainConfig:
    """Command-line flags -> ``PretrainConfig`` (defaults from the dataclasses)."""
    grid, model, cfg = GridSpec(), AutoencoderConfig(), PretrainConfig()
    p = argparse.ArgumentParser(
        prog="python -m fixrl.pretrain",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--grid",
        type=int,
        default=grid.n_pan,
        help="grid points per axis: GRID x GRID (pan, tilt) views per camera",
    )
    p.add_argument(
        "--image-size",
        type=int,
        default=grid.image_size,
        help="rendered RGB side (px); must match the env's image_size",
    )
    p.add_argument(
        "--gray-size",
        type=int,
        default=grid.gray_size,
        help="gray image side (px), the autoencoder's input",
    )
    p.add_argument(
        "--detector-input",
        choices=DETECTOR_INPUTS,
        default=grid.detector_input,
        help="what the detector reads: gray (the paper's) or rgb (colour); each has "
        "its own cache",
    )
    for f in fields(AutoencoderConfig):
        if f.name not in ("image_size", "channels"):
            p.add_argument(
                f"--{f.name.replace('_', '-')}",
                type=int,
                default=getattr(model, f.name),
                help=f"autoencoder {f.name}",
            )
    for name in ("epochs", "batch_size", "warmup_steps"):
        p.add_argument(
            f"--{name.replace('_', '-')}",
            type=int,
            default=None,
            help=f"default per input: {INPUT_DEFAULTS}",
        )
    for name in ("lr", "val_fraction", "seed", "threads"):
        default = getattr(cfg, name)
        p.add_argument(
            f"--{name.replace('_', '-')}", type=type(default), default=default
        )
    p.add_argument(
        "--out",
        default=None,
        help="cache folder (default $FIXRL_CACHE or ~/.cache/fixrl)",
    )
    p.add_argument("--no-progress", action="store_true", help="no tqdm bars")
    a = p.parse_args(argv)
    grid = GridSpec(a.grid, a.grid, a.image_size, a.gray_size, a.detector_input)
    model = AutoencoderConfig(
        a.gray_size, a.conv_channels, a.hidden, a.code, CHANNELS[a.detector_input]
    )
    return PretrainConfig(
        grid=grid,
        model=model,
        epochs=a.epochs,
        batch_size=a.batch_size,
        warmup_steps=a.warmup_steps,
        lr=a.lr,
        val_fraction=a.val_fraction,
        seed=a.seed,
        threads=a.threads,
        cache=a.out,
        progress=not a.no_progress,
    )


def main(argv: list[str] | None = None) -> dict:
    cfg = parse_args(argv)
    print(json.dumps({"config": repr(cfg)}))
    summary = pretrain(cfg)
    print(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()
