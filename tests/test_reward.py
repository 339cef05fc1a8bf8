"""Tests of the reward terms: eqs. 7-10 and the vergence penalty (SIII-C)."""

import math

import pytest
import torch
from tensordict import TensorDict

from fixrl import keys
from fixrl.transforms import FixationReward, VergencePenalty
from fixrl.transforms.reward import fixation_reward

CENTRE = torch.tensor([100.0, 100.0])
D_MAX = 200 / math.sqrt(2)


def _step_td(left, right, joints=(0.1, 0.0, 0.8)):
    return TensorDict(
        {
            keys.DETECTION_LEFT: torch.tensor(left),
            keys.DETECTION_RIGHT: torch.tensor(right),
            keys.PROJECTION_LEFT: torch.tensor(left),
            keys.PROJECTION_RIGHT: torch.tensor(right),
            keys.JOINTS: torch.tensor(joints),
        },
        batch_size=[],
    )


def test_reward_one_at_centre_minus_one_at_d_max():
    """r^c = 1 at the image centre and -1 at d_max (eq. 7)."""
    assert FixationReward().d_max == pytest.approx(141.4213, abs=1e-3)
    assert float(fixation_reward(CENTRE, CENTRE, D_MAX)) == pytest.approx(1.0)
    corner = torch.tensor([0.0, 0.0])
    assert float(fixation_reward(corner, CENTRE, D_MAX)) == pytest.approx(-1.0)
    half = CENTRE + torch.tensor([D_MAX / 2, 0.0])
    assert float(fixation_reward(half, CENTRE, D_MAX)) == pytest.approx(0.0, abs=1e-6)


def test_reward_clamped_beyond_d_max_and_nan_scores_minus_one():
    """Beyond d_max (projections outside the image) and NaN positions give -1."""
    far = torch.tensor([[500.0, 100.0], [float("nan"), float("nan")]])
    assert fixation_reward(far, CENTRE, D_MAX).squeeze(-1).tolist() == [-1.0, -1.0]


def test_a_reward_exponent_sharpens_the_reward_near_fixation():
    """r = 1 - 2 (d / d_max)^p: the ends of eq. 7 kept, 2 px from the centre worth
    2 sqrt(2 / d_max) = 0.238 at p = 1/2 against 2 * 2 / d_max = 0.028 at p = 1,
    which is eq. 7 to the bit; the weak and the supervised terms both take it; p
    outside (0, 1] is refused by the learner, <= 0 by the transform."""
    d = torch.tensor([[0.0, 0.0], [2.0, 0.0], [D_MAX, 0.0], [300.0, 0.0]])
    sharp = fixation_reward(CENTRE + d, CENTRE, D_MAX, exponent=0.5).squeeze(-1)
    expected = [1.0, 1 - 2 * math.sqrt(2 / D_MAX), -1.0, -1.0]
    assert sharp.tolist() == pytest.approx(expected, abs=1e-6)
    assert 1 - sharp[1] == pytest.approx(0.2379, abs=1e-4)
    paper = fixation_reward(CENTRE + d, CENTRE, D_MAX)
    assert torch.equal(fixation_reward(CENTRE + d, CENTRE, D_MAX, 1.0), paper)
    assert 1 - paper[1].item() == pytest.approx(4 / D_MAX, abs=1e-6)
    td = _step_td([102.0, 100.0], [100.0, 97.0])
    for term in (FixationReward(exponent=0.5), FixationReward.supervised(exponent=0.5)):
        left = term._call(td.clone())[keys.REWARD_LEFT]
        assert left.item() == pytest.approx(expected[1], abs=1e-6)
    with pytest.raises(ValueError, match="exponent must be > 0, got 0"):
        FixationReward(exponent=0.0)


def test_terms_add_up_to_total():
    """reward = reward_left + reward_right + reward_vergence when composed."""
    fr, vp = FixationReward(), VergencePenalty()
    td = _step_td([100.0, 100.0], [130.0, 90.0], joints=(-0.1, 0.0, 0.8))
    vp._call(fr._call(td))
    total = td[keys.REWARD_LEFT] + td[keys.REWARD_RIGHT] + td[keys.REWARD_VERGENCE]
    assert td[keys.REWARD_VERGENCE].item() == -0.5  # diverging: penalised
    assert torch.allclose(td[keys.REWARD], total)


def test_supervised_equals_weak_when_detection_is_truth():
    """r_sup (eqs. 9-10) equals r (eqs. 7-8) when the detection is the projection."""
    weak, sup = FixationReward(), FixationReward.supervised()
    assert sup.in_keys == [keys.PROJECTION_LEFT, keys.PROJECTION_RIGHT]
    a = weak._call(_step_td([80.0, 120.0], [10.0, 30.0]))[keys.REWARD]
    b = sup._call(_step_td([80.0, 120.0], [10.0, 30.0]))[keys.REWARD]
    assert torch.equal(a, b) and a.item() < 1.0


def test_vergence_penalty_range():
    """Only vergence (J1 - J2) outside [v_min, v_max] is penalised, by -weight."""
    vp = VergencePenalty(weight=0.3)
    q = torch.tensor(
        [[0.0, 0.0, 0.8], [0.15, 0.0, 0.8], [-0.05, 0.0, 0.8], [0.4, 0.0, 0.8]]
    )
    td = TensorDict({keys.JOINTS: q}, batch_size=[4])
    assert vp._call(td)[keys.REWARD_VERGENCE].squeeze(-1).tolist() == pytest.approx(
        [0.0, 0.0, -0.3, -0.3]
    )
