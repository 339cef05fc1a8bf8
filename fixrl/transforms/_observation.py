"""Shared behaviour of fixrl's observation transforms."""

from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.envs import Transform


class ObservationTransform(Transform):
    """A transform whose ``_call`` writes observations: applied at reset too, and, on
    recorded transitions (a replay-buffer batch), to both the root and ``"next"``."""

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._call(tensordict)
        if "next" in tensordict.keys():
            self._call(tensordict.get("next"))
        return tensordict
