"""``RewardMedianFilter``: a temporal median of the reward terms (after [11]).

Beyond the paper: its introduction cites [11], which filtered the temporal reward
signal with a moving average, and notes that such a filter also alters noiseless
rewards. A median is the impulse-robust form of that moving average. This transform
replaces each camera's weak reward term r^c_t (eq. 7) by the median of its last k raw
values *within the episode* and moves the total ``reward`` by the same amount, so that
the terms still add up to it. An impulse that lasts fewer than (k + 1) / 2 steps is
removed; a genuine change shows up a step later (the price of [11]'s approach).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from fixrl import keys

WINDOW = 3  # k: the shortest window that removes a one-step impulse


class RewardMedianFilter(Transform):
    """Median of each reward term over the last ``window`` steps of the episode.

    The state, the last k-1 raw terms (``history_key``, shape ``(*batch, n_terms,
    k-1)``, NaN where the episode has fewer steps), lives in the tensordict as
    ``RewardSum``'s running sum does: written at reset (NaN, honouring a partial
    ``"_reset"`` mask) and into ``"next"`` at each step, read back from the root at
    the next step. Early in an episode the median is over the steps so far (the mean
    of the two middle values for an even count).

    Put it right after ``FixationReward`` (it reads and rewrites its terms) and before
    terms that should not be filtered, e.g. ``VergencePenalty``.

    Keyword Args:
        window: k >= 2 (default 3).
        term_keys: the terms to filter, default ``(REWARD_LEFT, REWARD_RIGHT)``.
        reward_key: the total, moved by the sum of the terms' changes.
        history_key: where the state is kept.
    """

    def __init__(
        self,
        *,
        window: int = WINDOW,
        term_keys: Sequence[NestedKey] = (keys.REWARD_LEFT, keys.REWARD_RIGHT),
        reward_key: NestedKey = keys.REWARD,
        history_key: NestedKey = keys.REWARD_MEDIAN_HISTORY,
    ):
        if window < 2:
            raise ValueError(f"window must be >= 2 steps (1 = no filter), got {window}")
        super().__init__(in_keys=list(term_keys), out_keys=list(term_keys))
        self.window, self.reward_key, self.history_key = window, reward_key, history_key

    def _empty_history(self, shape: torch.Size, device) -> torch.Tensor:
        return torch.full(
            (*shape, len(self.in_keys), self.window - 1), float("nan"), device=device
        )

    def _step(
        self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
    ) -> TensorDictBase:
        history = tensordict.get(self.history_key, None)
        if history is None:  # stepped without a reset through this transform
            history = self._empty_history(next_tensordict.shape, next_tensordict.device)
        raw = torch.cat([next_tensordict.get(k) for k in self.in_keys], dim=-1)
        values = torch.cat([history, raw.unsqueeze(-1)], dim=-1)
        median = torch.nanquantile(values, 0.5, dim=-1)  # (*batch, n_terms)
        for i, key in enumerate(self.in_keys):
            next_tensordict.set(key, median[..., i : i + 1])
        reward = next_tensordict.get(self.reward_key)
        next_tensordict.set(
            self.reward_key, reward + (median - raw).sum(-1, keepdim=True)
        )
        next_tensordict.set(self.history_key, values[..., 1:])
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        shape = tensordict_reset.shape
        fresh = self._empty_history(shape, tensordict_reset.device)
        old = tensordict.get(self.history_key, None) if tensordict is not None else None
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        if old is not None and mask is not None:
            # partial reset: only the envs flagged in "_reset" start a new history
            mask = mask.reshape(shape)[..., None, None]
            fresh = torch.where(mask, fresh, old)
        tensordict_reset.set(self.history_key, fresh)
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "RewardMedianFilter needs the episode's past rewards: use "
            "it inside a TransformedEnv, not on replay-buffer samples"
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.history_key] = Unbounded(
            (*observation_spec.shape, len(self.in_keys), self.window - 1),
            dtype=torch.float32,
            device=observation_spec.device,
        )
        return observation_spec
