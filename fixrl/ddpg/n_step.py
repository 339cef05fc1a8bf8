"""n-step returns on the collected stream, before the filtered buffer (beyond paper).

DrQ-v2 learns from pixels with 3-step returns. Here a transition of n steps from t
stores

    r_t + gamma r_{t+1} + ... + gamma^(k-1) r_{t+k-1},  s_{t+k},  steps_to_next_obs = k

with k = n, or fewer where the episode ends first (windows never cross an episode:
the end is a truncation, so s_{t+k} is still bootstrapped, with gamma^k). The
transition is an inlier only when all k one-step transitions are: a reward the GP
filter flagged never enters a sum. TorchRL's ``MultiStep`` post-processor works within
one collected batch, and its ``MultiStepTransform`` on the buffer needs the stream
unfiltered, so the windows are made here, between the filter and the buffer; the
last steps of a batch wait for the next one (``pending``). Checkpoints fall on episode
boundaries, where nothing is pending, so a resume needs no extra state.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from fixrl import keys

STEPS_KEY = "steps_to_next_obs"  # read by the loss: gamma ** steps_to_next_obs


class NStepReturns:
    """Consecutive one-step transitions in, n-step transitions out (see module)."""

    def __init__(self, n: int, gamma: float):
        if int(n) != n or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n} (--n-step)")
        self.n, self.gamma = int(n), float(gamma)
        self.pending: TensorDictBase | None = None

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        """The n-step transitions whose windows ``batch`` completes, in time order.
        ``batch``: one env's consecutive transitions, flat (T,)."""
        td = batch if self.pending is None else torch.cat([self.pending, batch])
        done = td.get(("next", "done")).reshape(-1).tolist()
        starts, lengths = [], []
        for t in range(td.shape[0]):
            k = 0
            while t + k < td.shape[0] and k < self.n:
                k += 1
                if done[t + k - 1]:
                    break
            if k < self.n and not done[t + k - 1]:  # the window's end is not here yet
                break
            starts.append(t)
            lengths.append(k)
        cut = starts[-1] + 1 if starts else 0
        self.pending = td[cut:] if cut < td.shape[0] else None
        return self._windows(td, starts, lengths)

    def _windows(self, td: TensorDictBase, starts: list[int], lengths: list[int]):
        start = torch.tensor(starts, dtype=torch.long)
        k = torch.tensor(lengths, dtype=torch.long)
        out = td[start].clone()
        last = start + k - 1
        nxt = td.get("next")
        out.set("next", nxt[last].clone())
        reward = nxt.get(keys.REWARD).reshape(td.shape[0], -1)
        inlier = nxt.get(keys.INLIER).reshape(td.shape[0], -1)
        total = torch.zeros(len(starts), reward.shape[-1], dtype=reward.dtype)
        kept = torch.ones(len(starts), inlier.shape[-1], dtype=torch.bool)
        for i in range(self.n):
            inside = (i < k).unsqueeze(-1)
            row = torch.minimum(start + i, last)
            total += torch.where(inside, self.gamma**i * reward[row], 0.0)
            kept &= torch.where(inside, inlier[row], True)
        out.set(
            ("next", keys.REWARD), total.reshape(out.get(("next", keys.REWARD)).shape)
        )
        out.set(
            ("next", keys.INLIER), kept.reshape(out.get(("next", keys.INLIER)).shape)
        )
        out.set(STEPS_KEY, k.reshape(-1, 1).to(reward.dtype))
        return out
