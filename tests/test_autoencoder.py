"""Tests of the tied autoencoder (Fig. 5) and of its pretraining (SII-C1a)."""

import numpy as np
import pytest
import torch

from fixrl.models import AutoencoderConfig, TiedAutoencoder
from fixrl.pretrain import PretrainConfig, load_autoencoders
from fixrl.pretrain.data import GridSpec, grid_joints
from fixrl.pretrain.train import COMMAND, train_autoencoder

TINY = AutoencoderConfig(image_size=16, conv_channels=2, hidden=32, code=8)


def test_tied_weight_is_one_parameter():
    """Encoder and decoder use the same Parameter object, not a copy."""
    ae = TiedAutoencoder(TINY)
    names = [n for n, _ in ae.named_parameters()]
    assert names.count("tied_weight") == 1
    assert ae.tied_weight.shape == (TINY.code, TINY.hidden)
    assert not any("decoder" in n or "encoder" in n for n in names)


def test_tied_weight_gets_gradients_from_both_sides():
    """A loss on the code alone and one on the decoder alone both reach tied_weight."""
    ae = TiedAutoencoder(TINY)
    x = torch.rand(4, 1, 16, 16)
    ae.encode(x).sum().backward()
    from_encoder = ae.tied_weight.grad.clone()
    ae.zero_grad()
    ae.decode(torch.randn(4, TINY.code)).sum().backward()
    from_decoder = ae.tied_weight.grad.clone()
    assert from_encoder.abs().sum() > 0 and from_decoder.abs().sum() > 0
    assert ae.fc_in.weight.grad is None  # the decoder path does not touch the encoder


def test_shapes_and_range():
    """Any leading batch dims map to the same shape, values in [0, 1] (sigmoid)."""
    ae = TiedAutoencoder(TINY)
    with torch.no_grad():
        out = ae(torch.rand(3, 2, 1, 16, 16))
    assert out.shape == (3, 2, 1, 16, 16)
    assert 0.0 <= float(out.min()) and float(out.max()) <= 1.0


def test_short_training_lowers_loss():
    """A few Adam epochs on a tiny dataset lower the validation MSE."""
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (1, 16, 16))
    images = np.clip(base + rng.integers(-20, 20, (200, 16, 16)), 0, 255).astype(
        np.uint8
    )
    cfg = PretrainConfig(model=TINY, epochs=15, batch_size=32, lr=3e-3, progress=False)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a tiny model: thread sync would dominate on a busy CPU
    try:
        _, metrics = train_autoencoder(images, cfg)
    finally:
        torch.set_num_threads(threads)
    history = metrics["history"]
    assert history[-1]["val_mse"] < 0.5 * history[0]["val_mse"]
    assert metrics["n_val"] == 20


def test_grid_is_per_camera_and_distinct():
    """The grid gives n_pan * n_tilt distinct (pan, tilt) views per camera."""

    class Sim:
        joint_low, joint_high = np.array([-1.0, -1.0, 0.2]), np.array([1.0, 1.0, 1.0])

    q = grid_joints(Sim(), GridSpec(4, 3, 64, 16))
    assert q.shape == (12, 3)
    assert len({(a, c) for a, _, c in q}) == 12 and np.allclose(q[:, 0], q[:, 1])
    assert q.min(0).tolist() == [-1.0, -1.0, 0.2] and q.max(0).tolist() == [
        1.0,
        1.0,
        1.0,
    ]


def test_missing_checkpoint_names_the_command(tmp_path):
    """No checkpoint: the error says which command makes one."""
    with pytest.raises(FileNotFoundError, match=COMMAND.replace(".", r"\.")):
        load_autoencoders("0123456789abcdef", tmp_path)


def test_stale_checkpoint_names_the_command(tmp_path):
    """A checkpoint made for another scene is refused, naming the command."""
    folder = tmp_path / "autoencoders" / "aaaa"
    folder.mkdir(parents=True)
    ae = TiedAutoencoder(TINY)
    for camera in ("left", "right"):
        torch.save(
            {
                "state_dict": ae.state_dict(),
                "config": TINY.to_dict(),
                "scene_hash": "bbbb",
            },
            folder / f"{camera}.pt",
        )
    with pytest.raises(ValueError, match="stale.*python -m fixrl.pretrain"):
        load_autoencoders("aaaa", tmp_path)
    with pytest.raises(FileNotFoundError, match="stale.*python -m fixrl.pretrain"):
        load_autoencoders("cccc", tmp_path)
