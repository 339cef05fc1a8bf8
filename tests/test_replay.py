"""The filtered replay buffer T_buf (Algorithm 1, lines 12-14)."""

import pytest
import torch
from tensordict import TensorDict

from fixrl import keys
from fixrl.training.replay import make_filtered_buffer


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
