"""ImpulseNoise on the real env: the requested rate, run length, and rate 0 = exact."""

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from fixrl import keys
from fixrl.envs import StereoFixationEnv
from fixrl.transforms.impulse_noise import ImpulseNoise, run_start_probability

IMPULSE = keys.IMPULSE

SIZE = 32
STEPS = 1400  # 40 episodes of 35 steps


def _rollout(rate: float, run_length: int, seed: int = 0):
    env = TransformedEnv(
        StereoFixationEnv("train", seed=seed, image_size=SIZE),
        Compose(ImpulseNoise(rate=rate, run_length=run_length)),
    )
    env.set_seed(seed)
    with torch.no_grad():
        td = env.rollout(STEPS, break_when_any_done=False)
    env.close()
    return td["next"]


def test_rate_zero_is_the_exact_detection():
    nxt = _rollout(0.0, 1)
    assert torch.equal(nxt[keys.DETECTION_LEFT], nxt[keys.PROJECTION_LEFT])
    assert torch.equal(nxt[keys.DETECTION_RIGHT], nxt[keys.PROJECTION_RIGHT])
    assert not nxt[IMPULSE].any()


@pytest.mark.parametrize(
    ("rate", "run_length", "tol"), [(0.1, 1, 0.02), (0.1, 5, 0.04)]
)
def test_realised_rate_matches_the_requested_one(rate, run_length, tol):
    impulse = _rollout(rate, run_length)[IMPULSE]
    assert impulse.shape == (STEPS, 2)
    assert abs(impulse.float().mean().item() - rate) < tol


def test_persistent_impulses_hold_one_wrong_position_for_the_run_length():
    """Runs of one held wrong position last 5 steps; only a reset (episode end) cuts
    one short; outside runs the detection is exact."""
    nxt = _rollout(0.1, 5)
    impulse, det = nxt[IMPULSE][:, 0], nxt[keys.DETECTION_LEFT]
    exact = nxt[keys.PROJECTION_LEFT]
    assert torch.equal(det[~impulse], exact[~impulse])
    episode_end = nxt["done"].reshape(-1)
    runs, start = [], None  # (length, ends at an episode's end)
    for t in range(STEPS):
        same = start is not None and torch.equal(det[t], det[start])
        if start is not None and not (impulse[t] and same):
            runs.append((t - start, bool(episode_end[t - 1])))
            start = None
        if impulse[t] and start is None:
            start = t
    assert len(runs) >= 10
    assert all(n == 5 for n, at_end in runs if not at_end)
    assert all(n <= 5 for n, _ in runs)


def test_start_probability_gives_the_rate():
    for rate, n in [(0.03, 1), (0.03, 10), (0.3, 4)]:
        s = run_start_probability(rate, n)
        assert n * s / (n * s + 1 - s) == pytest.approx(rate)


def test_bad_values_are_refused_and_specs_hold():
    with pytest.raises(ValueError, match="rate must be in"):
        ImpulseNoise(rate=1.0)
    with pytest.raises(ValueError, match="run_length"):
        ImpulseNoise(rate=0.1, run_length=0)
    env = TransformedEnv(
        StereoFixationEnv("train", seed=0, image_size=SIZE),
        ImpulseNoise(rate=0.2),
    )
    check_env_specs(env)
    env.close()
