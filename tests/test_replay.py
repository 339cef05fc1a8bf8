"""The filtered replay buffer T_buf (Algorithm 1, lines 12-14)."""

import pytest
import torch
from tensordict import TensorDict

from fixrl import keys
from fixrl.ddpg.replay import make_filtered_buffer


def transitions(n: int, *, start: int = 0, outlier_every: int = 4) -> TensorDict:
    """n transitions; ``obs`` numbers them; every k-th is flagged as an outlier."""
    idx = torch.arange(start, start + n)
    inlier = (idx % outlier_every != 0).unsqueeze(-1)
    nxt = TensorDict({"obs": idx.float().unsqueeze(-1) + 1, keys.INLIER: inlier}, [n])
    return TensorDict({"obs": idx.float().unsqueeze(-1), "next": nxt}, [n])


@pytest.mark.parametrize("storage", ["lazy_tensor", "memmap"])
def test_never_stores_flagged_and_counts(storage, tmp_path):
    """No stored transition is flagged; n_dropped and n_seen are exact."""
    rb = make_filtered_buffer(100, storage=storage, scratch_dir=tmp_path / "mm")
    for start in range(0, 40, 10):
        rb.extend(transitions(10, start=start))
    rb.extend(transitions(4, start=40, outlier_every=1))  # all flagged: nothing stored
    stored = rb[:]
    assert len(rb) == 30 and rb.n_dropped == 14 and rb.n_seen == 44
    assert stored["next", keys.INLIER].all()
    assert not (stored["obs"].squeeze(-1).long() % 4 == 0).any()
    assert rb.sample().batch_size == (16,)  # N_b


def test_batched_collector_shape_and_single_add():
    """(envs, T) batches are flattened by the mask; a single flagged add is refused."""
    rb = make_filtered_buffer(50, batch_size=4)
    rb.extend(transitions(12).reshape(3, 4))
    assert len(rb) == 9 and rb.n_dropped == 3
    rb.add(transitions(1)[0])  # obs 0: flagged
    assert len(rb) == 9 and rb.n_dropped == 4


def test_missing_inlier_key_names_the_fix():
    """Transitions without the filter's key fail with an error naming the fix."""
    rb = make_filtered_buffer(10)
    with pytest.raises(KeyError, match="GPOutlierFilter"):
        rb.extend(transitions(3).exclude(("next", keys.INLIER)))


def test_dumps_loads_round_trip_with_counters(tmp_path):
    """dumps/loads restore the stored transitions and the counters."""
    rb = make_filtered_buffer(64)
    rb.extend(transitions(20))
    rb.dumps(tmp_path / "rb")
    new = make_filtered_buffer(64)
    new.loads(tmp_path / "rb")
    assert len(new) == len(rb) == 15
    assert (new.n_dropped, new.n_seen) == (5, 20)
    torch.testing.assert_close(new[:]["obs"], rb[:]["obs"])
    new.extend(transitions(8, start=20))
    assert new.n_dropped == 7 and len(new) == 21


def test_bad_storage_names_the_choices():
    """An unknown storage name lists the valid ones."""
    with pytest.raises(ValueError, match="lazy_tensor"):
        make_filtered_buffer(10, storage="disk")


def test_gray_images_are_stored_as_uint8_and_sampled_as_float():
    """QuantizeGray: the storage holds uint8 (a quarter of float32's bytes), samples
    come back as float in [0, 1] within half a gray level of what was added."""
    from fixrl.ddpg.replay import QuantizeGray

    rb = make_filtered_buffer(20, batch_size=8)
    rb.append_transform(QuantizeGray())
    gray = {k: torch.rand(6, 1, 50, 50) for k in (keys.GRAY_LEFT, keys.GRAY_RIGHT)}
    nxt = TensorDict({**gray, keys.INLIER: torch.ones(6, 1, dtype=torch.bool)}, [6])
    rb.extend(TensorDict({**gray, "next": nxt}, [6]))
    storage = rb._storage._storage
    for key in (keys.GRAY_LEFT, ("next", keys.GRAY_RIGHT)):
        assert storage[key].dtype == torch.uint8
    out = rb[:]
    assert out[keys.GRAY_LEFT].dtype == torch.float32
    assert (out[keys.GRAY_LEFT] - gray[keys.GRAY_LEFT]).abs().max() <= 0.5 / 255 + 1e-6


@pytest.mark.parametrize("policy_input", ["gray", "anomaly"])
def test_a_float_gray_checkpoint_buffer_is_refused_on_resume(policy_input):
    """A buffer holding float32 images (the old checkpoints) fails clearly, whatever
    images pi reads."""
    from fixrl.ddpg.replay import IMAGE_KEYS, QuantizeGray, check_quantized_storage

    def filled(transform: bool):
        rb = make_filtered_buffer(20, batch_size=4)
        if transform:
            rb.append_transform(QuantizeGray(policy_input))
        gray = {k: torch.rand(3, 1, 50, 50) for k in IMAGE_KEYS[policy_input]}
        nxt = {**gray, keys.INLIER: torch.ones(3, 1, dtype=torch.bool)}
        rb.extend(TensorDict({**gray, "next": TensorDict(nxt, [3])}, [3]))
        return rb

    check_quantized_storage(filled(True), "ckpt")
    check_quantized_storage(make_filtered_buffer(5), "ckpt")  # empty: nothing to check
    with pytest.raises(ValueError, match="fresh --run-dir"):
        check_quantized_storage(filled(False), "ckpt")


def _stream(rewards, dones, inliers):
    """One-step transitions as the learner stores them (images left out)."""
    from tensordict import TensorDict

    from fixrl import keys

    n = len(rewards)
    col = lambda v, dtype: torch.tensor(v, dtype=dtype).reshape(n, 1)  # noqa: E731
    return TensorDict(
        {
            keys.JOINTS: torch.arange(n, dtype=torch.float32).reshape(n, 1),
            "next": {
                keys.JOINTS: torch.arange(1, n + 1, dtype=torch.float32).reshape(n, 1),
                keys.REWARD: col(rewards, torch.float32),
                "done": col(dones, torch.bool),
                keys.INLIER: col(inliers, torch.bool),
            },
        },
        batch_size=[n],
    )


def test_n_step_targets_equal_a_hand_computation():
    """3-step returns with gamma 0.5 on two batches with an episode end inside the
    first: sums, next states, horizons and inlier flags by hand; the last steps of a
    batch wait for the next one."""
    from fixrl import keys
    from fixrl.ddpg.n_step import STEPS_KEY, NStepReturns

    n_step = NStepReturns(3, 0.5)
    first = n_step(_stream([1, 2, 3, 4, 5, 6], [0, 0, 1, 0, 0, 0], [1, 1, 1, 1, 0, 1]))
    # t=0: 1 + 2/2 + 3/4; t=1: 2 + 3/2 (the episode ends at t=2); t=2: 3;
    # t=3: 4 + 5/2 + 6/4, with the flagged t=4 inside; t=4, 5 wait
    assert first.get(("next", keys.REWARD)).reshape(-1).tolist() == [2.75, 3.5, 3, 8]
    assert first.get(STEPS_KEY).reshape(-1).tolist() == [3, 2, 1, 3]
    assert first.get(("next", keys.JOINTS)).reshape(-1).tolist() == [3, 3, 3, 6]
    assert first.get(("next", keys.INLIER)).reshape(-1).tolist() == [1, 1, 1, 0]
    assert first.get(keys.JOINTS).reshape(-1).tolist() == [0, 1, 2, 3]
    second = n_step(_stream([7, 8], [0, 1], [1, 1]))
    # t=4: 5 + 6/2 + 7/4 (flagged); t=5: 6 + 7/2 + 8/4; then 7 + 8/2 and 8, ending
    assert second.get(("next", keys.REWARD)).reshape(-1).tolist() == [
        9.75,
        11.5,
        11.0,
        8.0,
    ]
    assert second.get(STEPS_KEY).reshape(-1).tolist() == [3, 3, 2, 1]
    assert second.get(("next", keys.INLIER)).reshape(-1).tolist() == [0, 1, 1, 1]
    assert n_step.pending is None  # nothing waits at an episode end


def test_n_step_of_one_is_the_one_step_transition():
    from fixrl import keys
    from fixrl.ddpg.n_step import NStepReturns

    stream = _stream([1, 2, 3], [0, 0, 1], [1, 0, 1])
    out = NStepReturns(1, 0.5)(stream)
    assert out.get(("next", keys.REWARD)).reshape(-1).tolist() == [1, 2, 3]
    assert out.get(("next", keys.INLIER)).reshape(-1).tolist() == [1, 0, 1]
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        NStepReturns(0, 0.5)
