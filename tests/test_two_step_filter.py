"""The filter's two-step test (beyond the paper) on the real env with known impulses:
its keys, that it drops a subset of what the paper's test drops, and that it blames an
isolated impulse on the one transition whose reward read it."""

import dataclasses

import pytest
import torch
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import check_env_specs

from fixrl import keys
from fixrl.config.learner import PAPER_LEARNER, LearnerConfig
from fixrl.config.saved import fingerprint
from fixrl.envs import StereoFixationEnv
from fixrl.transforms.detection_change import CAMERA_JOINTS, DetectionChange
from fixrl.transforms.gp_filter import GPOutlierFilter
from fixrl.transforms.impulse_noise import ImpulseNoise

SIZE = 32


def _env(rate: float, seed: int = 0) -> TransformedEnv:
    env = TransformedEnv(
        StereoFixationEnv("train", seed=seed, image_size=SIZE),
        Compose(
            InitTracker(),
            ImpulseNoise(rate=rate, seed=seed),
            DetectionChange(camera_joints=CAMERA_JOINTS, two_step=True),
        ),
    )
    env.set_seed(seed)
    return env


def _rollout(rate: float, steps: int, seed: int = 0):
    torch.manual_seed(seed)  # the random actions
    env = _env(rate, seed)
    with torch.no_grad():
        td = env.rollout(steps, break_when_any_done=False)
    env.close()
    return td


def test_two_step_keys_span_t_minus_1_to_t_plus_1():
    env = _env(0.2)
    check_env_specs(env)
    env.close()
    td = _rollout(0.2, 140)  # 4 episodes
    det = torch.stack([td[keys.DETECTION_LEFT], td[keys.DETECTION_RIGHT]], -2)
    det_next = torch.stack(
        [td["next", keys.DETECTION_LEFT], td["next", keys.DETECTION_RIGHT]], -2
    )
    first = td["is_init"].reshape(-1)  # the first step of each episode
    assert int(first.sum()) == 4
    change_2 = td["next", keys.DETECTION_CHANGE_2_PX]
    assert torch.isnan(change_2[first]).all()
    later = ~first
    # row t's root detection is D_t; the row before holds D_{t-1} in its root
    expected = torch.linalg.vector_norm(det_next[1:] - det[:-1], dim=-1)
    torch.testing.assert_close(change_2[1:][later[1:]], expected[later[1:]])
    q = td[keys.JOINTS]
    step_2 = td["next", keys.JOINT_STEP_NORM_2]
    left = torch.linalg.vector_norm(
        (td["next", keys.JOINTS][1:] - q[:-1])[:, [0, 2]], dim=-1
    )
    torch.testing.assert_close(step_2[1:, 0][later[1:]], left[later[1:]])


@pytest.fixture(scope="module")
def judged():
    """One stream with 10 % isolated impulses per camera, judged by both tests."""
    td = _rollout(0.1, 2100)
    out = {}
    for two_step in (False, True):
        gp_filter = GPOutlierFilter(
            n_gp=1000, likelihood="student_t", two_step=two_step
        )
        result = gp_filter(td.clone())
        out[two_step] = (
            ~result["next", keys.INLIER].reshape(-1)[1000:],
            gp_filter.precision_recall(),
        )
    corrupted = td[("next", *keys.IMPULSE)].any(-1).reshape(-1)[1000:]
    return out, corrupted


def test_two_step_drops_a_subset_of_the_papers_drops(judged):
    out, _ = judged
    paper, two_step = out[False][0], out[True][0]
    assert bool((two_step <= paper).all())
    assert int(two_step.sum()) < int(paper.sum())


def test_two_step_blames_an_isolated_impulse_on_one_transition(judged):
    """The paper's test also drops the clean transition after each impulse (its
    precision stays near 1/2); the two-step test keeps it and loses no recall."""
    out, corrupted = judged
    (p_paper, r_paper), (p_two, r_two) = out[False][1], out[True][1]
    assert int(corrupted.sum()) > 100
    assert p_paper < 0.65
    assert p_two > p_paper + 0.15 and p_two > 0.75
    assert r_two > 0.85 and r_two > r_paper - 0.05


def test_two_step_without_its_keys_names_the_fix():
    td = _rollout(0.0, 35)
    del td["next", keys.DETECTION_CHANGE_2_PX]
    with pytest.raises(KeyError, match=r"DetectionChange\(two_step=True\)"):
        GPOutlierFilter(n_gp=10, two_step=True)(td)


def test_a_new_option_at_its_default_keeps_old_fingerprints():
    """Checkpoints made before ``filter_two_step`` existed resume: the default config
    of those releases (today's with ``PAPER_LEARNER``, the learner before 0.3.0) has
    the fingerprint it had before the option (pinned)."""
    before = LearnerConfig(**PAPER_LEARNER)
    assert fingerprint(before) == "7201d915a1f9c659"
    noisy = LearnerConfig(**PAPER_LEARNER, reward="noisy", seed=3)
    assert fingerprint(noisy) == "85c5044ae4e2bbdd"
    on = dataclasses.replace(before, filter_two_step=True)
    assert fingerprint(on) != fingerprint(before)
    assert fingerprint(LearnerConfig()) != fingerprint(before)  # 0.3.0's defaults
    # adapt_overlap at its default (in line, as before it) keeps them too
    adaptive = dataclasses.replace(LearnerConfig(), adapt_background=True)
    assert fingerprint(adaptive) != fingerprint(
        dataclasses.replace(adaptive, adapt_overlap=True)
    )
