"""The reward terms: ``FixationReward`` (eqs. 7-10) and ``VergencePenalty`` (SIII-C).

Each term is written under its own key (``REWARD_LEFT``, ``REWARD_RIGHT``,
``REWARD_VERGENCE``, registered in the observation spec and also written at reset as
the value of the reset state) and added into ``reward`` at each step, so that in
``Compose(..., FixationReward(), VergencePenalty())`` the total is
``reward = reward_left + reward_right + reward_vergence``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import Transform

from fixrl import keys
from fixrl.constants import FULL_IMAGE_SIZE


def fixation_reward(
    position: torch.Tensor, centre: torch.Tensor, d_max: float, exponent: float = 1.0
) -> torch.Tensor:
    """r^c = 2((d_max - ||P_O - P_I||) / d_max - 1/2), clamped to [-1, 1] (eq. 7 / 9).

    (..., 2) positions -> (..., 1) rewards; a NaN position (object behind the camera or
    absent) scores -1. Beyond the paper, ``exponent`` p < 1 sharpens the reward near
    fixation, r^c = 1 - 2 (d / d_max)^p: the same range, the same -1 at d_max, and a
    slope that grows without bound as d -> 0 (p = 1: eq. 7 itself, computed as the
    paper writes it).
    """
    if not exponent > 0:
        raise ValueError(f"reward exponent must be > 0, got {exponent}")
    d = torch.linalg.vector_norm(position - centre, dim=-1, keepdim=True)
    if exponent == 1.0:
        r = 2 * ((d_max - d) / d_max - 0.5)
    else:
        r = 1 - 2 * (d / d_max).pow(exponent)
    r = r.clamp(-1.0, 1.0)
    return torch.where(torch.isnan(r), torch.full_like(r, -1.0), r)


class _RewardTerm(Transform):
    """Writes terms (observation spec) at reset and step, adds them to ``reward``."""

    _accumulate = True  # add to an existing total (False: set it)

    def __init__(self, in_keys: Sequence, out_keys: Sequence, reward_key):
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self.reward_key = reward_key

    def terms(self, tensordict: TensorDictBase) -> list[torch.Tensor]:
        raise NotImplementedError

    def _write_terms(self, tensordict: TensorDictBase) -> list[torch.Tensor]:
        values = self.terms(tensordict)
        for key, value in zip(self.out_keys, values, strict=True):
            tensordict.set(key, value)
        return values

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        values = self._write_terms(next_tensordict)
        total = torch.stack(values).sum(0)
        previous = next_tensordict.get(self.reward_key, None)
        if previous is not None and self._accumulate:
            total = total + previous
        next_tensordict.set(self.reward_key, total)
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self._write_terms(tensordict_reset)  # no reward at reset, only the terms
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        # replay-buffer use: a transition's reward belongs to its "next" state
        target = tensordict.get("next") if "next" in tensordict.keys() else tensordict
        self._call(target)
        return tensordict

    def _term_spec(self, observation_spec: Composite) -> Composite:
        raise NotImplementedError

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        return self._term_spec(observation_spec)

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        if self.reward_key not in reward_spec.keys(True, True):
            reward_spec[self.reward_key] = Unbounded((1,), dtype=torch.float32)
        return reward_spec


class FixationReward(_RewardTerm):
    """Per-camera fixation rewards and their sum (eqs. 7-8; 9-10 via ``supervised``).

    Keyword Args:
        in_keys: (left, right) positions P^c in the frame, default the detections
            ``(DETECTION_LEFT, DETECTION_RIGHT)`` (the weakly supervised reward).
        out_keys: per-camera terms, default ``(REWARD_LEFT, REWARD_RIGHT)``.
        reward_key: the total, default ``"reward"``; r_left + r_right is *set* there
            (replacing the reward-free env's 0).
        frame_size: side of the square frame (200); P_I is its centre.
        d_max: distance scoring -1; default the largest distance from P_I to a point
            of the image, the half diagonal frame_size / sqrt(2) = 141.42 px.
        exponent: beyond the paper, p of r = 1 - 2 (d / d_max)^p (``fixation_reward``);
            1: eq. 7.
    """

    _accumulate = False  # the first reward term: it sets the total

    def __init__(
        self,
        *,
        in_keys: Sequence = (keys.DETECTION_LEFT, keys.DETECTION_RIGHT),
        out_keys: Sequence = (keys.REWARD_LEFT, keys.REWARD_RIGHT),
        reward_key=keys.REWARD,
        frame_size: int = FULL_IMAGE_SIZE,
        d_max: float | None = None,
        exponent: float = 1.0,
    ):
        if len(in_keys) != len(out_keys):
            raise ValueError(
                f"in_keys {in_keys} and out_keys {out_keys} differ in length"
            )
        d_max = frame_size / math.sqrt(2) if d_max is None else float(d_max)
        if not d_max > 0:
            raise ValueError(f"d_max must be > 0 px, got {d_max}")
        if not exponent > 0:
            raise ValueError(f"reward exponent must be > 0, got {exponent}")
        super().__init__(in_keys, out_keys, reward_key)
        self.d_max, self.exponent = d_max, float(exponent)
        self.register_buffer("centre", torch.full((2,), frame_size / 2.0))

    @classmethod
    def supervised(cls, **kwargs) -> FixationReward:
        """The supervised reward r_sup (eqs. 9-10): the same function of the exact
        projections ``("truth", "projection_left"/"projection_right")``."""
        return cls(in_keys=(keys.PROJECTION_LEFT, keys.PROJECTION_RIGHT), **kwargs)

    def terms(self, tensordict: TensorDictBase) -> list[torch.Tensor]:
        return [
            fixation_reward(
                tensordict.get(k).to(torch.float32),
                self.centre.to(tensordict.device or "cpu"),
                self.d_max,
                self.exponent,
            )
            for k in self.in_keys
        ]

    def _term_spec(self, observation_spec: Composite) -> Composite:
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            spec = observation_spec[in_key]
            observation_spec[out_key] = Bounded(
                -1.0,
                1.0,
                (*spec.shape[:-1], 1),
                dtype=torch.float32,
                device=spec.device,
            )
        return observation_spec


class VergencePenalty(_RewardTerm):
    """-weight when the vergence J1 - J2 leaves [v_min, v_max] (SIII-C, first trick).

    Positive pan turns a camera to the right, so vergence = left pan - right pan > 0
    means the optical axes converge; < 0 diverge. Fixating an object 0.6-1.0 m away with
    the 0.1 m baseline needs about 5.7-9.5 deg; the default range [0, 20] deg penalises
    divergence and a convergence twice the largest one a tabletop object needs.

    Keyword Args:
        joints_key: q = (J1, J2, J3), default ``JOINTS``.
        out_key: the term, default ``REWARD_VERGENCE``.
        reward_key: the total it is added to, default ``"reward"``.
        v_min, v_max: allowed vergence range in radians (0 and 20 deg).
        weight: the penalty's size (0.5: a quarter of the fixation reward's range
            [-2, 2]).
    """

    def __init__(
        self,
        *,
        joints_key=keys.JOINTS,
        out_key=keys.REWARD_VERGENCE,
        reward_key=keys.REWARD,
        v_min: float = 0.0,
        v_max: float = math.radians(20.0),
        weight: float = 0.5,
    ):
        if not v_min < v_max:
            raise ValueError(f"need v_min < v_max (rad), got [{v_min}, {v_max}]")
        if weight < 0:
            raise ValueError(f"weight must be >= 0, got {weight}")
        super().__init__([joints_key], [out_key], reward_key)
        self.v_min, self.v_max, self.weight = float(v_min), float(v_max), float(weight)

    def terms(self, tensordict: TensorDictBase) -> list[torch.Tensor]:
        q = tensordict.get(self.in_keys[0])
        vergence = (q[..., 0:1] - q[..., 1:2]).to(torch.float32)
        outside = (vergence < self.v_min) | (vergence > self.v_max)
        return [outside.to(torch.float32) * -self.weight]

    def _term_spec(self, observation_spec: Composite) -> Composite:
        spec = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Bounded(
            -self.weight,
            0.0,
            (*spec.shape[:-1], 1),
            dtype=torch.float32,
            device=spec.device,
        )
        return observation_spec
