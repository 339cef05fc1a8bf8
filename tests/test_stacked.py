"""The stacked (one-call) autoencoder forward equals the per-camera forwards."""

import copy

import pytest
import torch
from tensordict import TensorDict

from fixrl import keys
from fixrl.models import AutoencoderConfig, StackedAutoencoders, TiedAutoencoder
from fixrl.transforms.anomaly import AnomalyDetection

CFG = AutoencoderConfig(image_size=50, conv_channels=3, hidden=48, code=8)


def _pair(seed=0):
    torch.manual_seed(seed)
    return [TiedAutoencoder(CFG).eval(), TiedAutoencoder(CFG).eval()]


@pytest.mark.parametrize("lead", [(), (1,), (5,), (2, 3)])
def test_stacked_forward_equals_per_camera(lead):
    aes = _pair()
    x = torch.rand(2, *lead, 1, 50, 50)
    with torch.no_grad():
        ref = torch.stack([aes[c](x[c]) for c in range(2)])
        out = StackedAutoencoders(aes)(x)
    assert out.shape == ref.shape
    torch.testing.assert_close(out, ref, atol=1e-6, rtol=1e-6)


def test_members_share_the_stack_and_follow_load_state_dict():
    """No copy: a member's load_state_dict (in place) changes the stacked call."""
    aes = _pair()
    stacked = StackedAutoencoders(aes)
    view = stacked.stacked["fc_in.weight"][1]
    assert aes[1].fc_in.weight.data_ptr() == view.data_ptr()
    aes[1].load_state_dict(_pair(seed=7)[0].state_dict())
    x = torch.rand(2, 1, 1, 50, 50)
    with torch.no_grad():
        torch.testing.assert_close(stacked(x)[1], aes[1](x[1]), atol=1e-6, rtol=1e-6)
    aes[0].fc_out.weight = torch.nn.Parameter(torch.zeros_like(aes[0].fc_out.weight))
    assert not stacked.linked()
    with torch.no_grad():
        torch.testing.assert_close(stacked(x)[0], aes[0](x[0]), atol=1e-6, rtol=1e-6)
    assert stacked.linked()


def test_mismatched_configs_are_refused():
    with pytest.raises(ValueError, match="differ in config"):
        StackedAutoencoders([TiedAutoencoder(CFG), TiedAutoencoder()])


@pytest.mark.parametrize("batch", [(), (4,), (40,)])
def test_transform_stacked_equals_per_camera(batch):
    """Same detections and error maps with and without the stacked forward (the
    40-batch takes the per-camera path in both)."""
    aes = _pair()
    gray = torch.rand(*batch, 1, 50, 50)
    gray[..., 20:26, 30:34] = 0.0  # something to find
    td = TensorDict({keys.GRAY_LEFT: gray, keys.GRAY_RIGHT: gray.flip(-1)}, list(batch))
    maps = (keys.ERROR_MAP_LEFT, keys.ERROR_MAP_RIGHT)
    fast = AnomalyDetection(aes, error_map_keys=maps)
    slow = AnomalyDetection(copy.deepcopy(aes), error_map_keys=maps, stacked=False)
    assert fast._stacked is not None and slow._stacked is None
    a, b = fast(td.clone()), slow(td.clone())
    for key in maps:
        torch.testing.assert_close(a[key], b[key], atol=1e-6, rtol=1e-6)
    for key in (keys.DETECTION_LEFT, keys.DETECTION_RIGHT):
        torch.testing.assert_close(a[key], b[key], atol=1e-4, rtol=0)


def test_transform_state_dict_round_trip_keeps_stack_in_sync():
    fast = AnomalyDetection(_pair())
    other = AnomalyDetection(_pair(seed=3))
    fast.load_state_dict(other.state_dict())
    gray = torch.rand(1, 50, 50)
    td = TensorDict({keys.GRAY_LEFT: gray, keys.GRAY_RIGHT: gray}, [])
    assert fast(td.clone())[keys.DETECTION_LEFT].tolist() == (
        other(td.clone())[keys.DETECTION_LEFT].tolist()
    )


def test_a_detector_that_leaves_global_flags_never_switches_onednn(monkeypatch):
    """Small batches run with torch's global oneDNN flag switched off (and back);
    after ``leave_global_flags`` (the overlapped adaptive rounds, whose thread runs
    convolutions meanwhile) the flag stays as it is during the call too."""
    import fixrl.models.stacked as stacked_module

    seen, conv2d = [], stacked_module.F.conv2d

    def spy(*args, **kwargs):
        seen.append(torch.backends.mkldnn.enabled)
        return conv2d(*args, **kwargs)

    monkeypatch.setattr(stacked_module.F, "conv2d", spy)
    detector = AnomalyDetection(_pair())
    images = [torch.rand(1, 1, 50, 50), torch.rand(1, 1, 50, 50)]
    assert torch.backends.mkldnn.enabled
    detector.error_maps(images)
    detector.leave_global_flags()
    detector.error_maps(images)
    assert seen == [False, True] and torch.backends.mkldnn.enabled
