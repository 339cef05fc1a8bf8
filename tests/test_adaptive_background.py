"""The adaptive background model's parts: the masked loss, the drift signal, the
online adapter, the floor that follows it and their exact resume (synthetic images,
tiny autoencoders); and the training log's detection error near fixation."""

import copy

import pytest
import torch
from tensordict import TensorDict

from fixrl import keys
from fixrl.models.autoencoder import AutoencoderConfig, TiedAutoencoder
from fixrl.models.stacked import StackedAutoencoders
from fixrl.pretrain.adaptive import (
    DriftSignal,
    FloorFollower,
    HeldCentres,
    OnlineAdapter,
    blob_keep,
    masked_reconstruction_loss,
    trim_keep,
)
from fixrl.training.logs import near_fixation_detection
from fixrl.transforms.anomaly import channel_error
from fixrl.transforms.background import BackgroundErrors

SIZE = 16


def _autoencoder(seed: int = 0) -> TiedAutoencoder:
    torch.manual_seed(seed)
    cfg = AutoencoderConfig(image_size=SIZE, conv_channels=2, hidden=16, code=8)
    return TiedAutoencoder(cfg).eval()


def _table(n: int, brightness: float = 0.5) -> torch.Tensor:
    """(n, 1, S, S) images of a smooth 'table' with a little texture."""
    u = torch.linspace(0, 1, SIZE)
    base = brightness + 0.1 * torch.sin(6 * u)[None, :] * torch.cos(4 * u)[:, None]
    return base.expand(n, 1, SIZE, SIZE).clone()


def test_the_blob_is_left_out_of_the_loss_and_of_its_gradient():
    """No gradient reaches the reconstruction on masked pixels; kept ones get it."""
    image = torch.rand(2, 3, SIZE, SIZE)
    reconstruction = torch.rand(2, 3, SIZE, SIZE, requires_grad=True)
    keep = blob_keep(SIZE, torch.tensor([[8.0, 8.0], [3.0, 12.0]]), radius=3.0)
    masked_reconstruction_loss(image, reconstruction, keep).backward()
    grad = reconstruction.grad.abs().sum(1)
    assert (grad[~keep] == 0).all() and (grad[keep] > 0).all()
    assert not keep[0, 8, 8] and keep[0, 0, 0] and not keep[1, 12, 3]
    # the loss ignores what the masked pixels hold
    other = image.clone()
    other[~keep.unsqueeze(1).expand_as(other)] = 7.0
    assert torch.equal(
        masked_reconstruction_loss(image, reconstruction, keep),
        masked_reconstruction_loss(other, reconstruction, keep),
    )


def test_trimming_leaves_out_a_target_the_detection_missed():
    """--adapt-trim: a target away from the detection's disc, the most anomalous
    pixels of its frame, is left out too; the rest of the keep mask stays, and a
    fraction of 0 changes nothing. A fraction outside [0, 1) is refused."""
    torch.manual_seed(0)
    residual = 0.05 * torch.rand(2, SIZE, SIZE)
    residual[0, 1:4, 11:14] = 0.8  # 9 px: the target, missed by the detection
    residual[1, 6:9, 6:9] = 0.8  # found: inside the disc
    keep = blob_keep(SIZE, torch.tensor([[8.0, 8.0], [7.5, 7.5]]), radius=3.0)
    trimmed = trim_keep(residual, keep, fraction=9 / SIZE**2)
    assert not trimmed[0, 1:4, 11:14].any() and keep[0, 1:4, 11:14].all()
    assert torch.equal(trimmed[0] | ~keep[0], residual[0] < 0.8)  # only the target
    assert torch.equal(trimmed[1], keep[1])  # its target was in the disc already
    assert trim_keep(residual, keep, 0.0) is keep
    with pytest.raises(ValueError, match="trim fraction must be in"):
        trim_keep(residual, keep, 1.0)


def test_the_drift_signal_rises_on_a_lighting_change_and_stays_flat_without():
    ae = _autoencoder()
    keep = torch.ones(1, 8, SIZE, SIZE, dtype=torch.bool)
    with torch.no_grad():
        reference = channel_error(_table(8), ae(_table(8))).mean().item()
    still, changed = DriftSignal([reference], 0.2), DriftSignal([reference], 0.2)
    for _ in range(20):
        with torch.no_grad():
            same = channel_error(_table(8), ae(_table(8)))
            bright = channel_error(_table(8, 0.9), ae(_table(8, 0.9)))
        still.update(same[None], keep)
        changed.update(bright[None], keep)
    assert abs(still.ratio.item() - 1) < 1e-5
    assert changed.ratio.item() > 1.2


def test_the_adapter_learns_the_new_background_but_not_the_masked_target():
    """After a light change, updates on masked frames lower the background error;
    a bright target at the same place in every frame, masked, is not learned."""
    ae = _autoencoder()
    adapter = OnlineAdapter([ae], lr=3e-3, every=8, batch=8, updates=40, seed=1)
    frames = _table(8, 0.8)
    frames[:, :, 6:10, 6:10] = 1.0  # the target, always at the detection
    keep = blob_keep(SIZE, torch.full((8, 2), 8.0), radius=4.0)
    with torch.no_grad():
        before = channel_error(frames, ae(frames))
    adapter.observe([frames], [keep])
    assert adapter.due and adapter.step() is not None and not adapter.due
    with torch.no_grad():
        after = channel_error(frames, ae(frames))
    assert after[keep].mean() < 0.5 * before[keep].mean()
    # the target stays an anomaly: its error is still far above the background's
    assert after[:, 7:9, 7:9].mean() > 3 * after[keep].mean()


def test_the_adapter_resumes_exactly():
    """An adapter restored from its state_dict continues like the uninterrupted
    one: the same draws, the same weights."""

    def frames(i):
        return _table(4, 0.6 + 0.05 * i), torch.ones(4, SIZE, SIZE, dtype=torch.bool)

    whole = OnlineAdapter([_autoencoder()], every=4, batch=4, updates=2, memory=6)
    for i in range(3):
        whole.observe(*map(lambda x: [x], frames(i)))
        whole.step()
    state = copy.deepcopy(whole.state_dict())
    whole.observe(*map(lambda x: [x], frames(3)))
    whole.step()

    resumed = OnlineAdapter([_autoencoder(5)], every=4, batch=4, updates=2, memory=6)
    resumed.load_state_dict(state)
    resumed.observe(*map(lambda x: [x], frames(3)))
    resumed.step()
    for a, b in zip(
        whole.autoencoders[0].state_dict().values(),
        resumed.autoencoders[0].state_dict().values(),
        strict=True,
    ):
        assert torch.equal(a, b)


def test_a_detectors_stacked_autoencoders_follow_the_adapted_members():
    """The detector runs its cameras' autoencoders stacked; the adapter's in-place
    updates of the (frozen) members reach that stack."""
    aes = [_autoencoder(i) for i in range(2)]
    for ae in aes:
        ae.requires_grad_(False)
    stack = StackedAutoencoders(aes)
    x = torch.rand(2, 3, 1, SIZE, SIZE)
    with torch.no_grad():
        before = stack(x).clone()
    adapter = OnlineAdapter(aes, lr=1e-2, every=1, batch=3, updates=3)
    adapter.observe([x[0], x[1]], [torch.ones(3, SIZE, SIZE, dtype=torch.bool)] * 2)
    adapter.step()
    with torch.no_grad():
        after = stack(x)
        assert not torch.equal(before, after)
        for c, ae in enumerate(aes):
            assert torch.allclose(ae(x[c]), after[c], atol=1e-6)


def test_the_drift_calibrates_on_its_first_frames_and_resumes():
    """Without a reference, the first ``window`` frames set it (the same kept-pixel
    mean the drift follows); a restored signal continues identically."""
    drift = DriftSignal(window=8, smoothing=0.5)
    keep = blob_keep(SIZE, torch.full((4, 2), 2.0), radius=3.0)[None]
    level = torch.full((1, 4, SIZE, SIZE), 0.2)
    assert drift.update(level, keep) is None and drift.ratio is None
    assert drift.update(level, keep) is None  # 8 frames: the reference is set now
    assert drift.update(level, keep).item() == 1.0
    state = copy.deepcopy(drift.state_dict())
    first = drift.update(2 * level, keep).item()
    again = DriftSignal(window=8, smoothing=0.5)
    again.load_state_dict(state)
    assert first == again.update(2 * level, keep).item() == 1.5


def _floor() -> BackgroundErrors:
    """Two cameras, a 3 x 2 (pan, tilt) grid of 4 x 4 maps at 0.2."""
    maps = [torch.full((3, 2, 4, 4), 51, dtype=torch.uint8) for _ in range(2)]
    pans = [torch.tensor([-0.2, 0.0, 0.2])] * 2
    return BackgroundErrors(maps, pans, torch.tensor([-0.1, 0.1]))


def test_the_floor_follows_the_errors_outside_the_blob_at_the_nearest_pose():
    """Kept pixels of the nearest grid view move by ``rate`` towards the frame's
    error; the blob's pixels, the other views and the other camera keep theirs;
    small steps accumulate (the float copy), and a follower restored onto the
    pretrained floor continues identically; its state holds the touched views only."""
    floor = _floor()
    follower = FloorFollower(floor, rate=0.1)
    keep = torch.ones(1, 4, 4, dtype=torch.bool)
    keep[0, 1, 1] = False
    error = torch.full((1, 4, 4), 0.6)
    pan, tilt = torch.tensor([0.03]), torch.tensor([0.08])  # nearest: (1, 1)
    follower.observe(0, pan, tilt, error, keep)
    view = floor.maps_0[1, 1].float() / 255
    assert view[0, 0].item() == pytest.approx(0.24, abs=0.5 / 255)
    assert floor.maps_0[1, 1, 1, 1] == 51  # the blob's pixel
    assert (floor.maps_0[0] == 51).all() and (floor.maps_0[1, 0] == 51).all()
    assert (floor.maps_1 == 51).all()
    state = copy.deepcopy(follower.state_dict())
    tiny = torch.full((1, 4, 4), 0.2 + 2 / 255)  # steps of < 0.5 / 255 each
    for _ in range(60):
        follower.observe(1, pan, tilt, tiny, keep)
    assert floor.maps_1[1, 1, 0, 0] > 51  # not rounded away
    follower.observe(0, pan, tilt, error, keep)
    restored_floor = _floor()
    restored = FloorFollower(restored_floor, rate=0.1)
    restored.load_state_dict(state)
    for _ in range(60):
        restored.observe(1, pan, tilt, tiny, keep)
    restored.observe(0, pan, tilt, error, keep)
    assert follower.state_dict()["poses"].tolist() == [[0, 1, 1], [1, 1, 1]]
    assert torch.equal(restored_floor.maps_0, floor.maps_0)
    assert torch.equal(restored_floor.maps_1, floor.maps_1)
    with pytest.raises(ValueError, match="rate must be in"):
        FloorFollower(floor, rate=1.5)


def test_a_batch_of_frames_folds_into_the_floor_as_one_frame_after_the_other():
    """A batch whose frames sit at distinct poses, and one with a pose twice: the
    floor and the follower's views are those of observing its frames one by one."""
    generator = torch.Generator().manual_seed(0)
    errors = torch.rand(4, 4, 4, generator=generator)
    keep = torch.rand(4, 4, 4, generator=generator) > 0.3
    tilt = torch.tensor([-0.1, 0.1, 0.1, -0.1])
    for pans in ([-0.2, 0.0, 0.2, -0.2], [-0.2, 0.0, 0.2, 0.19]):  # (0, 0) twice; not
        pan = torch.tensor(pans)
        i, j = _floor().nearest_pose(0, pan, tilt)
        poses = list(zip(i.tolist(), j.tolist(), strict=True))
        assert len(set(poses)) == (3 if pans[3] < 0 else 4)
        batched, one_by_one = FloorFollower(_floor(), 0.3), FloorFollower(_floor(), 0.3)
        batched.observe(0, pan, tilt, errors, keep)
        for n in range(4):
            one_by_one.observe(
                0, pan[n : n + 1], tilt[n : n + 1], errors[n : n + 1], keep[n : n + 1]
            )
        assert torch.equal(batched.background.maps_0, one_by_one.background.maps_0)
        a, b = batched.state_dict(), one_by_one.state_dict()
        assert torch.equal(a["poses"], b["poses"]) and torch.equal(
            a["views"], b["views"]
        )


def test_the_log_measures_the_detector_near_fixation_only():
    """The median detection error and impulse rate over the cameras whose object
    projects within 10 px of the image centre (and in view), and over every camera
    whose object is in view."""
    projection = torch.tensor([[100.0, 100.0], [104.0, 97.0], [150.0, 40.0]])
    detection = projection + torch.tensor([[1.0, 0.0], [0.0, 30.0], [0.0, 3.0]])
    nxt = TensorDict(
        {
            keys.DETECTION_LEFT: detection,
            keys.DETECTION_RIGHT: detection,
            keys.PROJECTION_LEFT: projection,
            keys.PROJECTION_RIGHT: projection,
            keys.IN_VIEW_LEFT: torch.tensor([True, True, True]),
            keys.IN_VIEW_RIGHT: torch.tensor([False, True, True]),
        },
        batch_size=[3],
    )
    out = near_fixation_detection(nxt)
    # near: left frames 0 and 1, right frame 1 -> errors 1, 30, 30
    assert out["detection_near_px"] == pytest.approx(30.0)
    assert out["detection_near_impulses"] == pytest.approx(2 / 3)
    # every frame in view: left 0-2 and right 1-2 -> errors 1, 30, 3, 30, 3
    assert out["detection_px"] == pytest.approx(3.0)
    assert out["detection_impulses"] == pytest.approx(2 / 5)
    assert near_fixation_detection(nxt.exclude(keys.DETECTION_LEFT)) == {}


def _rounds(adapter: OnlineAdapter, rounds: range) -> list[dict]:
    """Feed ``rounds`` batches of a brightening table, one round each; after each,
    the detector's (``autoencoders``) and the trained weights. An overlapped round
    is waited for before the trained weights are read (it is not taken: the next
    round takes it), since its thread writes them while it runs."""
    out = []
    for i in rounds:
        frames = _table(4, 0.5 + 0.05 * i)
        adapter.observe([frames], [torch.ones(4, SIZE, SIZE, dtype=torch.bool)])
        adapter.step()
        live = copy.deepcopy(adapter.autoencoders[0].state_dict())
        adapter.wait()
        out.append(
            {"live": live, "trained": copy.deepcopy(adapter.trained[0].state_dict())}
        )
    return out


def _equal(a: dict, b: dict) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a)


def test_overlapped_rounds_are_the_in_line_rounds_one_round_later():
    """--adapt-overlap: the rounds run on a thread, on a copy; the detector's
    autoencoders after round k are exactly the in-line adapter's after round k - 1
    (where the steps ran changes no number), and the copy's are its round k's."""
    kwargs = dict(lr=3e-3, every=4, batch=4, updates=2, memory=6, seed=3)
    in_line = _rounds(OnlineAdapter([_autoencoder()], **kwargs), range(4))
    overlapped = OnlineAdapter([_autoencoder()], overlap=True, **kwargs)
    pretrained = copy.deepcopy(overlapped.autoencoders[0].state_dict())
    out = _rounds(overlapped, range(4))
    overlapped.wait()
    assert _equal(out[0]["live"], pretrained)  # round 1 is still running
    for k in range(1, 4):
        assert _equal(out[k]["live"], in_line[k - 1]["live"])
    assert _equal(overlapped.trained[0].state_dict(), in_line[3]["live"])
    assert overlapped.take() is not None  # the last round, taken on demand
    assert _equal(overlapped.autoencoders[0].state_dict(), in_line[3]["live"])


def test_an_overlapped_adapter_resumes_exactly_with_a_round_pending():
    """A state saved while a round runs (it is waited for, not taken) restores the
    detector's weights, the trained copy and the pending round: the resumed adapter
    continues like the uninterrupted one."""
    kwargs = dict(every=4, batch=4, updates=2, memory=6, overlap=True)
    whole = OnlineAdapter([_autoencoder()], **kwargs)
    _rounds(whole, range(3))
    state = copy.deepcopy(whole.state_dict())
    assert state["pending"] and state["pending_loss"] is not None
    after = _rounds(whole, range(3, 5))
    resumed = OnlineAdapter([_autoencoder(5)], **kwargs)
    resumed.load_state_dict(state)
    again = _rounds(resumed, range(3, 5))
    for a, b in zip(after, again, strict=True):
        assert _equal(a["live"], b["live"]) and _equal(a["trained"], b["trained"])


def test_a_failed_overlapped_round_is_raised_in_the_caller():
    adapter = OnlineAdapter([_autoencoder()], every=1, batch=2, overlap=True)
    adapter.observe(
        [torch.rand(2, 3, SIZE, SIZE)], [torch.ones(2, SIZE, SIZE, dtype=bool)]
    )
    adapter.step()  # three channels into a one-channel autoencoder: fails there
    with pytest.raises(RuntimeError, match="update round failed"):
        adapter.wait()


def test_the_drift_against_the_pretrained_scene_ignores_where_the_policy_looks():
    """With ``expected`` (the empty scene's error at each frame's pose), a policy
    moving between poses of low and high background error reads no drift, where the
    run's first frames as reference would; the same poses with twice the error
    (a change of light) read 2."""
    keep = blob_keep(SIZE, torch.full((4, 2), 8.0), radius=3.0)[None]
    poses = [torch.full((1, 4, SIZE, SIZE), level) for level in (0.1, 0.3, 0.05)]
    pretrained = DriftSignal(smoothing=0.5)
    first_frames = DriftSignal(window=4, smoothing=0.5)
    for expected in [poses[0]] + [poses[1]] * 10:  # calibrated, then looks away
        assert pretrained.update(expected, keep, expected).item() == pytest.approx(1.0)
        first_frames.update(expected, keep)
    assert first_frames.ratio.item() > 2.9  # it reads the pose, not the scene
    for _ in range(30):
        for expected in poses:
            ratio = pretrained.update(2 * expected, keep, expected)
    assert ratio.item() == pytest.approx(2.0, rel=1e-3)
    state = copy.deepcopy(pretrained.state_dict())
    again = DriftSignal(smoothing=0.5)
    again.load_state_dict(state)
    assert torch.equal(
        again.update(poses[0], keep, poses[0]),
        pretrained.update(poses[0], keep, poses[0]),
    )


def test_the_disc_holds_through_a_jump_until_the_detection_returns_or_the_end():
    """One camera: the detection at (50, 50) jumps to (150, 150) at t = 2 (a jump
    against the move), stays there, returns at t = 5; later a second jump is held
    to the episode's end, and the next episode starts free."""
    hold = HeldCentres(cameras=1, release_px=10.0)
    target, other = torch.tensor([50.0, 50.0]), torch.tensor([150.0, 150.0])
    after = torch.stack([target, target, other, other, other, target + 3, target])
    before = torch.cat([target[None], after[:-1]])
    jumps = torch.tensor([False, False, True, False, False, True, False])
    done = torch.zeros(7, dtype=torch.bool)
    out = hold.centres(before[None], after[None], jumps[None], done)[0]
    for t in range(7):  # held at the target from the jump until it is back
        assert torch.equal(out[t], target if t in (2, 3, 4) else after[t]), t
    assert hold.held_frames == 3
    # a jump away at t = 1 of the next batch, then the episode ends at t = 2
    after = torch.stack([target, other, other, other])
    before = torch.cat([target[None], after[:-1]])
    jumps = torch.tensor([False, True, False, False])
    done = torch.tensor([False, False, True, False])
    saved = copy.deepcopy(hold.state_dict())
    out = hold.centres(before[None], after[None], jumps[None], done)[0]
    assert torch.equal(out[1], target) and torch.equal(out[2], target)
    assert torch.equal(out[3], other)  # a new episode: no hold without a jump
    resumed = HeldCentres(cameras=1, release_px=10.0)
    resumed.load_state_dict(saved)
    again = resumed.centres(before[None], after[None], jumps[None], done)[0]
    assert torch.equal(again, out) and resumed.held_frames == hold.held_frames
    with pytest.raises(ValueError, match="release_px > 0"):
        HeldCentres(cameras=1, release_px=0.0)
