"""The empty scene's error maps at every database pose (``BackgroundErrors``).

Computed once per scene and input after the autoencoders are trained (a forward pass
over both databases, seconds) and cached beside the checkpoints as
``background_errors.npz``; ``load_background`` makes it on first use for
checkpoints of earlier releases.
"""

from __future__ import annotations

import os

import torch

from fixrl.pretrain.data import CAMERAS, GridSpec, load_or_build_database
from fixrl.pretrain.occluders import OCCLUDER_SIZE
from fixrl.pretrain.train import background_errors, checkpoint_dir, load_autoencoders
from fixrl.transforms.anomaly import AnomalyDetection
from fixrl.transforms.background import FILE, BackgroundErrors


def load_background(
    scene_hash: str,
    cache: str | os.PathLike | None = None,
    *,
    detector_input: str = "gray",
    occluders: float = 0.0,
    occluder_size: float = OCCLUDER_SIZE,
    progress: bool = False,
) -> BackgroundErrors:
    """The cached ``BackgroundErrors`` of a scene's autoencoders (``occluders`` > 0:
    the denoising ones); computed from the pretraining database (rendered again if it
    was deleted) when missing."""
    variant = dict(
        detector_input=detector_input,
        occluders=occluders,
        occluder_size=occluder_size,
    )
    folder = checkpoint_dir(scene_hash, cache, **variant)
    if (folder / FILE).is_file():
        return BackgroundErrors.load(folder)
    models = load_autoencoders(scene_hash, cache, **variant)
    ckpt = torch.load(folder / f"{CAMERAS[0]}.pt", weights_only=True)
    spec = GridSpec(**{**ckpt["grid"], "detector_input": detector_input})
    data, _ = load_or_build_database(spec, cache=cache, progress=progress)
    background = background_errors(models, data, spec)
    background.save(folder)
    return background


def load_detector(
    scene_hash: str,
    cache: str | os.PathLike | None = None,
    *,
    detector_input: str = "gray",
    occluders: float = 0.0,
    occluder_size: float = OCCLUDER_SIZE,
    floor: bool = False,
    **kwargs,
) -> AnomalyDetection:
    """An ``AnomalyDetection`` on a scene's cached autoencoders (``python -m
    fixrl.pretrain``, with ``--detector-input rgb`` for colour ones, ``--occluders``
    for denoising ones) and, with ``floor``, their ``BackgroundErrors``; ``kwargs``
    go to ``AnomalyDetection``."""
    variant = dict(
        detector_input=detector_input,
        occluders=occluders,
        occluder_size=occluder_size,
    )
    models = load_autoencoders(scene_hash, cache, **variant)
    if floor:
        kwargs["background"] = load_background(scene_hash, cache, **variant)
    return AnomalyDetection(models, **kwargs)
