"""The stacked (one-call) autoencoder forward equals the per-camera forwards."""

import copy

import pytest
import torch
from tensordict import TensorDict

from fixrl import keys
from fixrl.models import AutoencoderConfig, StackedAutoencoders, TiedAutoencoder
from fixrl.models.stacked import match_layout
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


def test_the_fc_weights_are_stacked_in_the_rows_by_outputs_layout():
    """fc weights as contiguous (C, in, out); the members' (out, in) weights are
    transposed views of it, and a member still trains through them."""
    aes = _pair()
    stacked = StackedAutoencoders(aes)
    for name in ("fc_in.weight", "tied_weight", "fc_out.weight"):
        stack = stacked.stacked[name]
        assert stack.is_contiguous()
        member = dict(aes[1].named_parameters())[name]
        assert member.data_ptr() == stack[1].data_ptr()
        torch.testing.assert_close(member, stack[1].T, rtol=0, atol=0)
    opt = torch.optim.Adam(aes[0].parameters(), lr=1e-2, fused=True)
    x = torch.rand(4, 1, 50, 50)
    before = aes[0](x).detach()
    for _ in range(3):
        opt.zero_grad()
        (aes[0](x) - x).square().mean().backward()
        opt.step()
    with torch.no_grad():  # the stack saw the member's steps
        torch.testing.assert_close(
            StackedAutoencoders(aes)(torch.stack([x, x]))[0], aes[0](x)
        )
        assert not torch.equal(aes[0](x), before)


def test_match_layout_makes_a_loaded_adam_state_step_like_the_saved_one():
    """A state saved for contiguous weights, loaded for the stack's transposed
    views: without match_layout the fused step reads the moments in another order."""
    reference = _pair()[0]  # contiguous, as before the stack's layout
    saved_opt = torch.optim.Adam(reference.parameters(), lr=1e-2, fused=True)
    x = torch.rand(4, 1, 50, 50)

    def step(model, opt):
        opt.zero_grad()
        (model(x) - x).square().mean().backward()
        opt.step()

    for _ in range(2):
        step(reference, saved_opt)
    saved = copy.deepcopy(saved_opt.state_dict())
    for fix, expect_equal in ((match_layout, True), (lambda opt: None, False)):
        aes = _pair()
        StackedAutoencoders(aes)  # aes[0]'s fc weights become transposed views
        aes[0].load_state_dict(reference.state_dict())
        opt = torch.optim.Adam(aes[0].parameters(), lr=1e-2, fused=True)
        opt.load_state_dict(copy.deepcopy(saved))
        fix(opt)
        ahead = copy.deepcopy(reference)
        ahead_opt = torch.optim.Adam(ahead.parameters(), lr=1e-2, fused=True)
        ahead_opt.load_state_dict(copy.deepcopy(saved))
        step(ahead, ahead_opt)
        step(aes[0], opt)
        same = torch.allclose(aes[0].fc_out.weight, ahead.fc_out.weight, atol=1e-6)
        assert same is expect_equal
