"""``ImpulseNoise``: the exact detection corrupted by impulses at a known rate.

Beyond the paper. The paper's detector makes impulse errors at about 3 % of the steps
(SII-C3) and the GP filter of Algorithm 1 is there to remove them; the autoencoder
detectors of fixrl err differently (mostly persistently, on a few low-contrast
objects), so what the filter is worth cannot be measured on them at a chosen rate.
This transform writes a detection that is the true projection P_pr^c of each camera
except during impulses, where it is a uniformly random point of the image:

- ``run_length = 1`` (isolated): an impulse lasts one step, each step of each camera
  is one with probability ``rate``;
- ``run_length = L > 1`` (persistent): an impulse holds one wrong position for L
  steps; runs start with probability s = rate / (L (1 - rate) + rate) on a clean step,
  so that the long-run share of corrupted steps is ``rate`` (a renewal process of
  runs of L and geometric gaps of mean (1 - s) / s).

Which steps were corrupted is written under ``("truth", "impulse")`` (*batch, C) for
the filter's precision and recall; like all truth keys it never reaches the policy.
An episode starts clean (reset clears the runs, its detection is exact).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from fixrl import keys
from fixrl.constants import FULL_IMAGE_SIZE


def run_start_probability(rate: float, run_length: int) -> float:
    """s such that runs of ``run_length`` starting with probability s on each clean
    step corrupt a long-run share ``rate`` of the steps."""
    return rate / (run_length * (1.0 - rate) + rate)


class ImpulseNoise(Transform):
    """The exact detection (``in_keys``) with impulses -> the detection (``out_keys``).

    Keyword Args:
        rate: long-run share of corrupted steps per camera, in [0, 1).
        run_length: steps an impulse holds its wrong position (1: isolated).
        in_keys: the exact positions, default the true projections.
        out_keys: the detections written, default ``(DETECTION_LEFT, DETECTION_RIGHT)``.
        frame_size: side of the frame the random positions are drawn in (200).
        seed: seed of the transform's own generator (the impulses do not depend on
            torch's global stream, so a policy's noise does not move them).
    """

    def __init__(
        self,
        *,
        rate: float,
        run_length: int = 1,
        in_keys: Sequence = (keys.PROJECTION_LEFT, keys.PROJECTION_RIGHT),
        out_keys: Sequence = (keys.DETECTION_LEFT, keys.DETECTION_RIGHT),
        frame_size: int = FULL_IMAGE_SIZE,
        seed: int = 0,
    ):
        if not 0.0 <= rate < 1.0:
            raise ValueError(f"rate must be in [0, 1), got {rate}")
        if int(run_length) != run_length or run_length < 1:
            raise ValueError(f"run_length must be an integer >= 1, got {run_length}")
        if len(in_keys) != len(out_keys):
            raise ValueError(
                f"in_keys {in_keys} and out_keys {out_keys} differ in length"
            )
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self.rate, self.run_length = float(rate), int(run_length)
        self.start_probability = run_start_probability(self.rate, self.run_length)
        self.frame_size = frame_size
        self.generator = torch.Generator().manual_seed(seed)
        self._left: torch.Tensor | None = None  # steps left in each camera's run
        self._wrong: torch.Tensor | None = None  # each camera's held position

    def _exact(self, td: TensorDictBase) -> torch.Tensor:
        """(*batch, C, 2) exact positions; (re)makes the run state for their shape."""
        exact = torch.stack([td.get(k).to(torch.float32) for k in self.in_keys], -2)
        batch = exact.shape[:-1]
        if self._left is None or self._left.shape != batch:
            self._left = torch.zeros(batch, dtype=torch.long)
            self._wrong = torch.zeros(*batch, 2)
        return exact

    def _write(self, td: TensorDictBase, positions, impulse) -> TensorDictBase:
        for c, key in enumerate(self.out_keys):
            td.set(key, positions[..., c, :])
        td.set(keys.IMPULSE, impulse)
        return td

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        exact = self._exact(tensordict_reset)
        done = tensordict.get("_reset", None) if tensordict is not None else None
        if done is None:
            self._left.zero_()
        else:  # partial reset of a batched env: clear the reset rows only
            self._left[done.reshape(self._left.shape[:-1]).bool()] = 0
        clean = torch.zeros(self._left.shape, dtype=torch.bool)
        return self._write(tensordict_reset, exact, clean)

    def _step(
        self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
    ) -> TensorDictBase:
        exact = self._exact(next_tensordict)
        batch, g = self._left.shape, self.generator
        clean = self._left == 0
        start = clean & (torch.rand(batch, generator=g) < self.start_probability)
        if start.any():
            drawn = torch.rand(*batch, 2, generator=g) * self.frame_size
            self._wrong[start] = drawn[start]
            self._left[start] = self.run_length
        impulse = self._left > 0
        positions = torch.where(impulse.unsqueeze(-1), self._wrong, exact)
        self._left = (self._left - 1).clamp_(min=0)
        return self._write(next_tensordict, positions, impulse)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "ImpulseNoise is an env transform (a stateful stream of impulses); "
            "use it inside a TransformedEnv"
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            spec = observation_spec[in_key]
            observation_spec[out_key] = Unbounded(
                spec.shape, dtype=torch.float32, device=spec.device
            )
        lead = observation_spec[self.in_keys[0]].shape[:-1]
        observation_spec[keys.IMPULSE] = Unbounded(
            (*lead, len(self.in_keys)), dtype=torch.bool, device=spec.device
        )
        return observation_spec
