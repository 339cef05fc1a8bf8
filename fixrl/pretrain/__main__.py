"""``python -m fixrl.pretrain``: render the databases, train both autoencoders.

Examples::

    python -m fixrl.pretrain        # paper settings: 100 x 100 grid, 50 x 50 gray
    python -m fixrl.pretrain --detector-input rgb   # colour autoencoders
    python -m fixrl.pretrain --grid 10 --image-size 64 --gray-size 16 --epochs 2
    python -m fixrl.pretrain --out /tmp/cache --progress false  # another cache
    python -m fixrl.pretrain --detector-input rgb --occluders 0.5 --out /tmp/denoising
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Annotated

from fixrl.cli import parse
from fixrl.envs.scene_variation import SCENE_FIELDS, SceneConfig
from fixrl.models.autoencoder import AutoencoderConfig
from fixrl.options import NonNegativeInt, PositiveFloat, PositiveInt, Range
from fixrl.pretrain.data import GridSpec
from fixrl.pretrain.occluders import MIN_OCCLUDER_SIZE
from fixrl.pretrain.train import INPUT_DEFAULTS, PretrainConfig, pretrain
from fixrl.transforms.grayscale import CHANNELS, DetectorInput

# the defaults of the command line are those of the configs it fills
_GRID, _MODEL, _TRAIN = GridSpec(), AutoencoderConfig(), PretrainConfig()


@dataclass(frozen=True)
class PretrainOptions(SceneConfig):
    """The command line of ``python -m fixrl.pretrain``, flat; ``pretrain_config``
    maps it onto ``PretrainConfig``, ``GridSpec`` and ``AutoencoderConfig``. The
    scene's options (``SceneConfig``; default the paper's) say which empty table is
    rendered, e.g. ``--distractors 4`` for a cluttered one."""

    grid: PositiveInt = _GRID.n_pan
    """Grid points per axis: GRID x GRID (pan, tilt) views per camera."""
    image_size: PositiveInt = _GRID.image_size
    """Rendered RGB side (px); must match the env's image_size."""
    gray_size: PositiveInt = _GRID.gray_size
    """Gray image side (px), the autoencoder's input."""
    detector_input: DetectorInput = _GRID.detector_input
    """What the detector reads: gray (the paper's) or rgb (colour); each has its own
    cache."""
    conv_channels: PositiveInt = _MODEL.conv_channels
    """Autoencoder conv_channels: channels of the convolutional layer."""
    hidden: PositiveInt = _MODEL.hidden
    """Autoencoder hidden: width of the encoder's first FC layer."""
    code: PositiveInt = _MODEL.code
    """Autoencoder code: width of the code layer."""
    epochs: PositiveInt | None = None
    """Passes over the training split (None: the input's default, below)."""
    batch_size: PositiveInt | None = None
    """Images per Adam step (None: the input's default, below)."""
    warmup_steps: NonNegativeInt | None = None
    """Adam steps of learning-rate warm-up (None: the input's default, below)."""
    lr: PositiveFloat = _TRAIN.lr
    """Adam learning rate, cosine-annealed to 5 % of it."""
    val_fraction: Annotated[float, Range(0, 1, low_open=True, high_open=True)] = (
        _TRAIN.val_fraction
    )
    """Held-out share of each database."""
    seed: Annotated[int, Range(0, 2**32 - 1)] = _TRAIN.seed
    """Seeds the split, the initialisation and the batch order."""
    occluders: Annotated[float, Range(0, 1)] = _TRAIN.occluders
    """Share of the training images whose input carries a random occluder, the
    target staying the clean render (a denoising autoencoder; 0: the paper's)."""
    occluder_size: Annotated[float, Range(MIN_OCCLUDER_SIZE, 1)] = _TRAIN.occluder_size
    """The largest occluder's diameter, as a share of the image side."""
    threads: PositiveInt = _TRAIN.threads
    """torch intra-op threads."""
    out: str | None = None
    """Cache folder (default $FIXRL_CACHE or ~/.cache/fixrl)."""
    progress: bool = True
    """Show tqdm progress bars."""
    if_missing: bool = _TRAIN.if_missing
    """Pretrain only when these autoencoders are missing from the cache (keep them
    otherwise)."""


def pretrain_config(options: PretrainOptions) -> PretrainConfig:
    """The flat command line as the nested ``PretrainConfig``."""
    o = options
    scene = SceneConfig(**{name: getattr(o, name) for name in SCENE_FIELDS})
    grid = GridSpec(
        o.grid, o.grid, o.image_size, o.gray_size, o.detector_input, scene=scene
    )
    model = AutoencoderConfig(
        o.gray_size, o.conv_channels, o.hidden, o.code, CHANNELS[o.detector_input]
    )
    return PretrainConfig(
        grid=grid,
        model=model,
        epochs=o.epochs,
        batch_size=o.batch_size,
        warmup_steps=o.warmup_steps,
        lr=o.lr,
        val_fraction=o.val_fraction,
        seed=o.seed,
        occluders=o.occluders,
        occluder_size=o.occluder_size,
        threads=o.threads,
        cache=o.out,
        progress=o.progress,
        if_missing=o.if_missing,
    )


def parse_args(argv: list[str] | None = None) -> PretrainConfig:
    """Command-line flags -> ``PretrainConfig`` (defaults from the dataclasses)."""
    description = f"{__doc__}\nDefaults per detector input: {INPUT_DEFAULTS}"
    options = parse(
        PretrainOptions,
        argv,
        prog="python -m fixrl.pretrain",
        description=description,
    )
    return pretrain_config(options)


def main(argv: list[str] | None = None) -> dict:
    cfg = parse_args(argv)
    print(json.dumps({"config": repr(cfg)}))
    summary = pretrain(cfg)
    print(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()
