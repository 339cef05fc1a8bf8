"""Autoencoder pretraining on the empty table (SII-C1a): data, training, loading."""

from fixrl.pretrain.background import load_background, load_detector
from fixrl.pretrain.data import GridSpec, cache_dir, load_or_build_database
from fixrl.pretrain.train import (
    PretrainConfig,
    load_autoencoders,
    load_or_pretrain_autoencoders,
    pretrain,
)

__all__ = [
    "GridSpec",
    "PretrainConfig",
    "cache_dir",
    "load_autoencoders",
    "load_background",
    "load_detector",
    "load_or_build_database",
    "load_or_pretrain_autoencoders",
    "pretrain",
]
