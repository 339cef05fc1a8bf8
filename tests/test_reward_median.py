"""RewardMedianFilter: a temporal median of the reward terms (after [11])."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from fixrl import keys
from fixrl.envs import StereoFixationEnv
from fixrl.transforms import FixationReward, VergencePenalty
from fixrl.transforms.reward import fixation_reward
from fixrl.transforms.reward_median import RewardMedianFilter

EPISODE = 4


@pytest.fixture(scope="module")
def env():
    base = StereoFixationEnv(seed=0, image_size=32, max_steps=EPISODE)
    env = TransformedEnv(
        base,
        Compose(
            FixationReward.supervised(), RewardMedianFilter(window=3), VergencePenalty()
        ),
    )
    yield env
    env.close()


def _running_median(raw: torch.Tensor, window: int) -> torch.Tensor:
    """Median over the last ``window`` entries of one episode, (T, n) -> (T, n)."""
    out = [
        raw[max(0, t - window + 1) : t + 1].quantile(0.5, dim=0)
        for t in range(raw.shape[0])
    ]
    return torch.stack(out)


def test_specs_hold(env):
    """check_env_specs passes with the history key in the observation spec."""
    check_env_specs(env, seed=0)
    assert env.observation_spec[keys.REWARD_MEDIAN_HISTORY].shape == (2, 2)


def test_median_of_last_three_within_each_episode_and_terms_add_up(env):
    """Terms = running median of the raw eq. 9 terms, restarted at each reset; the
    terms still add up to the reward."""
    torch.manual_seed(0)
    roll = env.rollout(3 * EPISODE, break_when_any_done=False)
    nxt = roll["next"]
    centre = torch.tensor([100.0, 100.0])
    raw = torch.cat(
        [
            fixation_reward(nxt[k], centre, 200 / 2**0.5)
            for k in (keys.PROJECTION_LEFT, keys.PROJECTION_RIGHT)
        ],
        dim=-1,
    )
    filtered = torch.cat([nxt[keys.REWARD_LEFT], nxt[keys.REWARD_RIGHT]], dim=-1)
    for start in range(0, 3 * EPISODE, EPISODE):
        episode = slice(start, start + EPISODE)
        expected = _running_median(raw[episode], 3)
        assert torch.allclose(filtered[episode], expected, atol=1e-5)
        assert torch.allclose(filtered[start], raw[start])  # history restarted
    assert not torch.allclose(filtered, raw)  # the filter did something
    total = nxt[keys.REWARD_LEFT] + nxt[keys.REWARD_RIGHT] + nxt[keys.REWARD_VERGENCE]
    assert torch.allclose(nxt[keys.REWARD], total, atol=1e-6)


def test_one_step_impulse_is_removed():
    """A single-step impulse in a constant term does not reach the filtered reward."""
    filt = RewardMedianFilter(window=3, term_keys=[keys.REWARD_LEFT])
    state = filt._reset(TensorDict(), TensorDict())
    seen = []
    for value in (0.8, 0.8, -1.0, 0.8, 0.8):
        nxt = TensorDict(
            {
                keys.REWARD_LEFT: torch.tensor([value]),
                keys.REWARD: torch.tensor([value]),
            }
        )
        nxt = filt._step(state, nxt)
        history = nxt[keys.REWARD_MEDIAN_HISTORY]
        state = TensorDict({keys.REWARD_MEDIAN_HISTORY: history})
        seen.append(float(nxt[keys.REWARD]))
    assert seen == pytest.approx([0.8] * 5)


def test_partial_reset_clears_only_the_flagged_rows():
    """With a "_reset" mask, only the flagged envs start a new (NaN) history."""
    filt = RewardMedianFilter(window=3)
    old = torch.ones(2, 2, 2)
    prev = TensorDict(
        {keys.REWARD_MEDIAN_HISTORY: old, "_reset": torch.tensor([[True], [False]])},
        batch_size=[2],
    )
    out = filt._reset(prev, TensorDict(batch_size=[2]))[keys.REWARD_MEDIAN_HISTORY]
    assert torch.isnan(out[0]).all()
    assert torch.equal(out[1], old[1])


def test_bad_window_names_the_value():
    """window < 2 is refused with the value in the message."""
    with pytest.raises(ValueError, match="got 1"):
        RewardMedianFilter(window=1)
