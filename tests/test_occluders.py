"""Tests of the random occluders of the denoising autoencoder (beyond the paper)."""

import dataclasses
import shutil

import numpy as np
import pytest
import torch

from fixrl.models import AutoencoderConfig
from fixrl.pretrain import (
    PretrainConfig,
    load_autoencoders,
    load_background,
    pretrain,
)
from fixrl.pretrain.data import GridSpec
from fixrl.pretrain.occluders import MIN_OCCLUDER_SIZE, OCCLUDER_SIZE, occlude
from fixrl.pretrain.train import checkpoint_dir, train_autoencoder


def _images(n=64, side=32, seed=0):
    return torch.rand(n, 3, side, side, generator=torch.Generator().manual_seed(seed))


def test_occluders_are_seeded_bounded_and_local():
    """The same seed pastes the same occluders; each is one patch no wider than its
    bound, pixels outside it are untouched, values stay in [0, 1]."""
    x = _images()
    first = occlude(x, 1.0, 0.3, torch.Generator().manual_seed(1))
    again = occlude(x, 1.0, 0.3, torch.Generator().manual_seed(1))
    other = occlude(x, 1.0, 0.3, torch.Generator().manual_seed(2))
    assert torch.equal(first, again) and not torch.equal(first, other)
    assert 0.0 <= float(first.min()) and float(first.max()) <= 1.0
    changed = (first != x).any(1)  # (n, side, side)
    assert changed.flatten(1).any(1).all()  # every image carries one
    side = x.shape[-1]
    for mask in changed:
        rows, cols = np.nonzero(mask.numpy())
        # a rotated box of diameters <= 0.3 side fits in a square of 0.3 * sqrt(2)
        extent = 0.3 * side * 2**0.5 + 1
        assert np.ptp(rows) <= extent and np.ptp(cols) <= extent
    assert not torch.equal(x, first)  # the input itself is not written


def test_the_share_of_occluded_images_follows_fraction():
    x = _images(n=2000, side=8)
    assert occlude(x, 0.0, 0.5, torch.Generator().manual_seed(0)) is x
    out = occlude(x, 0.25, 0.5, torch.Generator().manual_seed(0))
    share = float((out != x).flatten(1).any(1).float().mean())
    assert 0.21 < share < 0.29


@pytest.mark.parametrize(
    ("fraction", "max_size", "match"),
    [
        (-0.1, 0.5, "fraction"),
        (1.5, 0.5, "fraction"),
        (0.5, 0.0, "max_size"),
        (0.5, MIN_OCCLUDER_SIZE / 2, "max_size"),
        (0.5, 1.5, "max_size"),
    ],
)
def test_bad_occluder_values_are_refused(fraction, max_size, match):
    with pytest.raises(ValueError, match=match):
        occlude(_images(n=2), fraction, max_size, torch.Generator())


@pytest.mark.parametrize(("name", "value"), [("occluders", 1.2), ("occluder_size", 0)])
def test_the_pretraining_config_refuses_bad_occluders(name, value):
    with pytest.raises(ValueError, match=name):
        PretrainConfig(**{name: value})


def test_denoising_pretraining_is_seeded_and_uses_the_occluders():
    """Two runs with occluders and one seed give the same weights; without them the
    weights differ (the inputs were occluded, the batch order is the same)."""
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (96, 3, 16, 16)).astype(np.uint8)
    model = AutoencoderConfig(
        image_size=16, conv_channels=2, hidden=16, code=4, channels=3
    )
    common = dict(model=model, epochs=2, batch_size=32, warmup_steps=0, progress=False)
    plain, _ = train_autoencoder(images, PretrainConfig(**common))
    first, _ = train_autoencoder(images, PretrainConfig(**common, occluders=0.5))
    again, _ = train_autoencoder(images, PretrainConfig(**common, occluders=0.5))
    pairs = list(zip(first.parameters(), again.parameters(), strict=True))
    assert all(torch.equal(a, b) for a, b in pairs)
    pairs = list(zip(plain.parameters(), first.parameters(), strict=True))
    assert not all(torch.equal(a, b) for a, b in pairs)


def test_denoising_autoencoders_have_their_own_cache_folder(tmp_path):
    """Pretrained with occluders, the autoencoders go to a folder of their own and
    load only when asked for with the same occluders; the plain ones' absence is
    reported with the command that makes them, and a checkpoint whose occluders
    differ from the folder's is refused."""
    grid = GridSpec(
        n_pan=3, n_tilt=3, image_size=64, gray_size=16, detector_input="rgb"
    )
    cfg = PretrainConfig(
        grid=grid, cache=tmp_path, epochs=1, progress=False, occluders=0.5
    )
    scene = pretrain(cfg)["scene_hash"]
    folder = checkpoint_dir(scene, tmp_path, "rgb", 0.5, OCCLUDER_SIZE)
    assert folder.name == "rgb-occluders0.5-0.5" and (folder / "left.pt").is_file()
    made = (folder / "left.pt").stat().st_mtime_ns
    kept = pretrain(dataclasses.replace(cfg, if_missing=True))  # --if-missing
    assert kept["kept"] and (folder / "left.pt").stat().st_mtime_ns == made
    load_autoencoders(scene, tmp_path, detector_input="rgb", occluders=0.5)
    assert load_background(scene, tmp_path, detector_input="rgb", occluders=0.5)
    with pytest.raises(FileNotFoundError, match="--detector-input rgb`"):
        load_autoencoders(scene, tmp_path, detector_input="rgb")
    command = "--detector-input rgb --occluders 0.2 --occluder-size 0.5"
    with pytest.raises(FileNotFoundError, match=command):
        load_autoencoders(scene, tmp_path, detector_input="rgb", occluders=0.2)
    plain = checkpoint_dir(scene, tmp_path, "rgb")
    shutil.copytree(folder, plain)  # denoising weights where the plain ones belong
    with pytest.raises(ValueError, match="occluders=0.5.*asked for occluders=0"):
        load_autoencoders(scene, tmp_path, detector_input="rgb")
