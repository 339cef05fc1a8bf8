"""The filtered transition buffer T_buf of Algorithm 1 (lines 2, 12-14).

Line 12-13: a transition is added to T_buf only if cond (the GP outlier filter's
``("next", "inlier")``, written by ``fixrl.transforms.gp_filter.GPOutlierFilter``).
Here the test is a replay-buffer transform whose inverse (write path) drops the
flagged rows, like torchrl's ``PolicyAgeFilter``, so a flagged transition never
reaches the storage; it counts what it saw and dropped in registered buffers, which
``ReplayBuffer.dumps``/``loads`` save with the transform state.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.transforms import Transform

from fixrl import keys

BATCH_SIZE = 16  # N_b, Table I
IMAGE_KEYS = {
    "gray": (keys.GRAY_LEFT, keys.GRAY_RIGHT),
    "rgb": (keys.POLICY_COLOR_LEFT, keys.POLICY_COLOR_RIGHT),
    "fovea": (keys.POLICY_FOVEA_LEFT, keys.POLICY_FOVEA_RIGHT),
    "anomaly": (keys.POLICY_ANOMALY_LEFT, keys.POLICY_ANOMALY_RIGHT),
    "gray_anomaly": (keys.POLICY_ANOMALY_LEFT, keys.POLICY_ANOMALY_RIGHT),
}
"""pi's images per ``--policy-input``: gray (the paper's), or beyond it colour,
gray with a fovea (the whole frame and its centre, two channels per camera), the
detector's error map, or the gray image and that map."""
POLICY_CHANNELS = {"gray": 1, "rgb": 3, "fovea": 2, "anomaly": 1, "gray_anomaly": 2}
"""Channels of each camera's image in pi's input, per ``--policy-input``."""


def stored_keys(policy_input: str = "gray") -> tuple:
    """What a transition keeps in T_buf: the observation pi and Q read (its images
    per ``policy_input``), the action, the next observation, the reward and the
    filter's decision (pixels, the detector's own images and truth stay out)."""
    images = IMAGE_KEYS[policy_input]
    return (
        *images,
        keys.JOINTS,
        keys.ACTION,
        *(("next", k) for k in images),
        ("next", keys.JOINTS),
        ("next", keys.REWARD),
        ("next", "done"),
        ("next", "terminated"),
        ("next", "truncated"),
        ("next", keys.INLIER),
    )


STORED_KEYS = stored_keys("gray")
"""``stored_keys`` of the paper's gray policy input."""
STORAGES = ("lazy_tensor", "memmap")


class DropOutliers(Transform):
    """Replay-buffer transform: drop transitions whose ``inlier_key`` is False.

    Write path only (``inv``); sampling passes through. Counters ``n_seen`` and
    ``n_dropped`` (transitions offered to / refused by the buffer).

    Keyword Args:
        inlier_key: the boolean decision, by default ``("next", "inlier")``.
    """

    def __init__(self, *, inlier_key: NestedKey = ("next", keys.INLIER)):
        super().__init__(in_keys=[], out_keys=[])
        self.inlier_key = inlier_key
        self.register_buffer("n_seen", torch.zeros((), dtype=torch.long))
        self.register_buffer("n_dropped", torch.zeros((), dtype=torch.long))

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase | None:
        inlier = tensordict.get(self.inlier_key, default=None)
        if inlier is None:
            raise KeyError(
                f"no {self.inlier_key!r} in the transitions given to the filtered "
                "buffer: put DetectionChange + GPOutlierFilter in the env's transforms "
                "(GPOutlierFilter(enabled=False) to keep everything)"
            )
        # (*batch, 1) -> (*batch): one decision per transition
        keep = inlier.reshape(tensordict.shape).bool()
        n = keep.numel()
        n_keep = int(keep.sum())
        self.n_seen += n
        self.n_dropped += n - n_keep
        if n_keep == n:
            return tensordict
        if n_keep == 0:
            return None  # the buffer stores nothing for this call
        return tensordict[keep]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict  # sampled data is already filtered

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict


class FilteredReplayBuffer(TensorDictReplayBuffer):
    """A ``TensorDictReplayBuffer`` whose first transform is :class:`DropOutliers`.

    ``n_seen``/``n_dropped`` read the transform's counters (ints, for logging).
    """

    def __init__(self, *, inlier_key: NestedKey = ("next", keys.INLIER), **kwargs):
        if "transform" in kwargs:
            raise ValueError(
                "FilteredReplayBuffer installs its own transform; add "
                "more with buffer.append_transform(...)"
            )
        super().__init__(transform=DropOutliers(inlier_key=inlier_key), **kwargs)

    @property
    def drop_outliers(self) -> DropOutliers:
        return next(t for t in self._transform if isinstance(t, DropOutliers))

    @property
    def n_seen(self) -> int:
        return int(self.drop_outliers.n_seen)

    @property
    def n_dropped(self) -> int:
        return int(self.drop_outliers.n_dropped)


def make_filtered_buffer(
    capacity: int,
    batch_size: int = BATCH_SIZE,
    *,
    storage: str = "lazy_tensor",
    scratch_dir: str | Path | None = None,
    inlier_key: NestedKey = ("next", keys.INLIER),
) -> FilteredReplayBuffer:
    """T_buf: a circular buffer of ``capacity`` inlier transitions, sampled by N_b.

    Args:
        capacity: the largest number of stored transitions (oldest overwritten).
        batch_size: N_b, transitions per sample (Table I: 16).
        storage: ``"lazy_tensor"`` (RAM) or ``"memmap"`` (memory-mapped files in
            ``scratch_dir``; allocated at the first write, so size it for images).
        scratch_dir: folder of the memmap files (``None``: a temporary folder).
        inlier_key: the boolean key of the filter's decision.
    """
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if storage == "lazy_tensor":
        store = LazyTensorStorage(capacity)
    elif storage == "memmap":
        store = LazyMemmapStorage(capacity, scratch_dir=scratch_dir)
    else:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    return FilteredReplayBuffer(
        storage=store, batch_size=batch_size, inlier_key=inlier_key
    )


class QuantizeGray(Transform):
    """Replay-buffer transform: pi's images stored as uint8, sampled as float.

    A float32 50x50 stereo pair is 20 kB; as uint8 it is 5 kB, which lets the
    paper-size buffer (and its checkpoints) fit in memory and on disk. ``policy_input``
    names the images: 'gray' (the paper's) or another input (``IMAGE_KEYS``).
    """

    def __init__(self, policy_input: str = "gray"):
        gray = list(IMAGE_KEYS[policy_input])
        gray += [("next", k) for k in gray]
        # the *_inv keys are what the buffer's extend (Transform.inv) converts: with
        # in_keys alone the storage silently kept float32
        super().__init__(
            in_keys=gray, out_keys=gray, in_keys_inv=gray, out_keys_inv=gray
        )

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.float().div_(255.0) if obs.dtype == torch.uint8 else obs

    def _inv_apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs * 255.0).round_().to(torch.uint8)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)


def check_quantized_storage(buffer, path) -> None:
    """Refuse a loaded buffer whose stored gray images are not uint8.

    Checkpoints written before ``QuantizeGray`` converted on ``extend`` hold float32
    images; new uint8 rows would be cast into that storage as 0-255 floats and sampled
    unscaled. Raises ValueError naming the checkpoint and what to do.
    """
    storage = getattr(buffer.storage, "_storage", None)
    images = {left for left, _ in IMAGE_KEYS.values()}  # every policy input's
    stored = [] if storage is None else [k for k in images if k in storage.keys()]
    if not stored:
        return  # an empty buffer: nothing stored yet
    dtype = storage.get(stored[0]).dtype
    if dtype != torch.uint8:
        raise ValueError(
            f"the replay buffer of checkpoint {path} stores gray images as {dtype}, "
            "not uint8 (written before QuantizeGray converted on extend): it cannot "
            "be resumed; start the run again in a fresh --run-dir"
        )
