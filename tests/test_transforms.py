"""The transform contract: TransformedEnv + check_env_specs, Compose, replay buffers."""

import cv2
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from fixrl import keys
from fixrl.envs import StereoFixationEnv
from fixrl.models import TiedAutoencoder
from fixrl.transforms import (
    AnomalyDetection,
    DownsampleGray,
    FixationReward,
    FoveatedGray,
    VergencePenalty,
)
from fixrl.transforms.error_map_images import ErrorMapImages
from fixrl.transforms.grayscale import to_fovea, to_gray

SIZE, GRAY = 64, 16


def _stack():
    aes = [
        TiedAutoencoder(image_size=GRAY, conv_channels=2, hidden=32, code=8)
        for _ in range(2)
    ]
    return [
        DownsampleGray(size=GRAY),
        AnomalyDetection(aes),
        FixationReward(),
        VergencePenalty(),
    ]


@pytest.fixture(scope="module")
def base_env():
    env = StereoFixationEnv(seed=0, image_size=SIZE, max_steps=5)
    yield env
    env.close()


def _env(base, *transforms):
    return TransformedEnv(base, Compose(*transforms))


@pytest.mark.parametrize(
    "case", ["gray", "gray+detect", "supervised", "vergence", "fovea", "anomaly"]
)
def test_each_transform_passes_check_env_specs(base_env, case):
    """Each transform alone (with what it needs) keeps the env's specs consistent."""
    gray, detect, _, _ = _stack()
    maps = AnomalyDetection(
        list(detect.autoencoders),
        error_map_keys=(keys.ERROR_MAP_LEFT, keys.ERROR_MAP_RIGHT),
    )
    transforms = {
        "gray": [gray],
        "gray+detect": [gray, detect],
        "supervised": [FixationReward.supervised()],
        "vergence": [VergencePenalty()],
        "fovea": [FoveatedGray(size=GRAY, fovea=GRAY)],
        "anomaly": [gray, maps, ErrorMapImages(with_gray=True)],
    }[case]
    env = _env(base_env, *transforms)
    check_env_specs(env, seed=0)
    out = env.observation_spec.keys(True, True)
    expected = {
        "gray": keys.GRAY_LEFT,
        "gray+detect": keys.DETECTION_RIGHT,
        "supervised": keys.REWARD_LEFT,
        "vergence": keys.REWARD_VERGENCE,
        "fovea": keys.POLICY_FOVEA_LEFT,
        "anomaly": keys.POLICY_ANOMALY_LEFT,
    }[case]
    assert expected in out
    if case in ("fovea", "anomaly"):
        assert env.observation_spec[expected].shape[-3:] == (2, GRAY, GRAY)


def test_error_map_images_are_the_clipped_maps_after_the_gray_image():
    """ErrorMapImages: channel 0 the gray image (gray_anomaly), then the error map
    clipped to [0, 1]; alone (anomaly) the clipped map; a missing map names the
    transform that writes it."""
    gray = torch.rand(3, 1, 8, 8)
    error = torch.linspace(-0.5, 1.5, 3 * 64).reshape(3, 8, 8)
    td = TensorDict(
        {
            keys.GRAY_LEFT: gray,
            keys.GRAY_RIGHT: gray,
            keys.ERROR_MAP_LEFT: error,
            keys.ERROR_MAP_RIGHT: 2 * error,
        },
        batch_size=[3],
    )
    both = ErrorMapImages(with_gray=True)(td.clone())
    image = both.get(keys.POLICY_ANOMALY_LEFT)
    assert image.shape == (3, 2, 8, 8)
    assert torch.equal(image[:, 0], gray[:, 0])
    assert torch.equal(image[:, 1], error.clamp(0, 1))
    alone = ErrorMapImages()(td.clone()).get(keys.POLICY_ANOMALY_RIGHT)
    assert torch.equal(alone, (2 * error).clamp(0, 1).unsqueeze(1))
    with pytest.raises(KeyError, match="AnomalyDetection with error_map_keys"):
        ErrorMapImages()(td.exclude(keys.ERROR_MAP_LEFT))


def test_the_fovea_shows_the_frame_centre_at_its_own_scale():
    """FoveatedGray's channel 0 is the whole gray frame (DownsampleGray's image);
    channel 1 is its central square: one camera pixel there is one fovea pixel at
    fovea = size, where the whole frame's image blurs it into a quarter. A fovea
    larger than the frame is refused."""
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    out = to_fovea(frame, size=GRAY, fovea=GRAY)
    assert out.shape == (2, GRAY, GRAY) and out.dtype == np.uint8
    np.testing.assert_array_equal(out[0], to_gray(frame, GRAY))
    centre = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
    top = (SIZE - GRAY) // 2
    np.testing.assert_array_equal(out[1], centre[top : top + GRAY, top : top + GRAY])
    # a bright dot one camera pixel right of the centre, on black
    dot = np.zeros((SIZE, SIZE, 3), np.uint8)
    dot[SIZE // 2, SIZE // 2 + 1] = 255
    moved = to_fovea(dot, size=GRAY, fovea=GRAY)
    assert moved[1].max() == 255 and moved[0].max() < 255 // 2
    grown = to_fovea(frame, size=GRAY, fovea=GRAY // 2)  # resized up to size
    assert grown.shape == (2, GRAY, GRAY)
    with pytest.raises(ValueError, match="fovea must be in"):
        to_fovea(frame, size=GRAY, fovea=SIZE + 1)
    pixels = torch.from_numpy(np.stack([frame, dot]))
    images = FoveatedGray(size=GRAY, fovea=GRAY)._apply_transform(pixels)
    assert images.shape == (2, 2, GRAY, GRAY) and images.dtype == torch.float32
    torch.testing.assert_close(images[0].mul(255).round().byte().numpy(), out)


def test_full_stack_specs_reset_and_terms_add_up(base_env):
    """Full Compose: specs hold, the first obs has a detection, the terms add up."""
    env = _env(base_env, *_stack())
    check_env_specs(env, seed=0)
    assert env.observation_spec[keys.GRAY_LEFT].shape == (1, GRAY, GRAY)
    td = env.reset()
    assert td[keys.DETECTION_LEFT].shape == (2,)
    assert 0 <= float(td[keys.DETECTION_LEFT].min()) <= 200
    roll = env.rollout(4)
    nxt = roll["next"]
    total = nxt[keys.REWARD_LEFT] + nxt[keys.REWARD_RIGHT] + nxt[keys.REWARD_VERGENCE]
    assert torch.allclose(nxt[keys.REWARD], total)
    assert roll[keys.GRAY_LEFT].dtype == torch.float32
    assert float(roll[keys.GRAY_LEFT].max()) <= 1.0


def test_stack_on_replay_buffer_batch(base_env):
    """As a replay buffer's transform, the stack relabels sampled raw transitions."""
    raw = base_env.rollout(6)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(10), batch_size=4, transform=Compose(*_stack())
    )
    rb.extend(raw)
    batch = rb.sample()
    nxt = batch["next"]
    assert batch[keys.GRAY_RIGHT].shape == (4, 1, GRAY, GRAY)
    assert nxt[keys.DETECTION_LEFT].shape == (4, 2)
    total = nxt[keys.REWARD_LEFT] + nxt[keys.REWARD_RIGHT] + nxt[keys.REWARD_VERGENCE]
    assert torch.allclose(nxt[keys.REWARD], total)


def test_supervised_reward_matches_projections(base_env):
    """FixationReward.supervised() in an env scores the exact projections (eq. 9)."""
    env = _env(base_env, FixationReward.supervised())
    nxt = env.rollout(3)["next"]
    centre = torch.tensor([100.0, 100.0])
    d = (nxt[keys.PROJECTION_LEFT] - centre).norm(dim=-1, keepdim=True)
    expected = (2 * ((141.4214 - d) / 141.4214 - 0.5)).clamp(-1, 1)
    assert torch.allclose(nxt[keys.REWARD_LEFT], expected, atol=1e-4)


def test_anomaly_state_dict_holds_both_autoencoders():
    """The autoencoders are registered submodules (state_dict) and stay in eval mode."""
    detect = _stack()[1]
    detect.train()
    assert any(k.startswith("autoencoders.1.") for k in detect.state_dict())
    assert not detect.autoencoders[0].training
