"""The gymnasium task: rewards equal the TorchRL transforms', vector envs, errors."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import step_mdp

from fixrl import keys
from fixrl.config.learner import learner_config
from fixrl.envs import GYM_ID, StereoFixationEnv
from fixrl.envs.scene_variation import SceneConfig
from fixrl.gym_task import INFO_KEYS, StereoFixationTask
from fixrl.pretrain import load_autoencoders, load_background
from fixrl.training.reward_env import build_env
from fixrl.transforms import (
    AnomalyDetection,
    DetectionChange,
    DownsampleColor,
    DownsampleGray,
    FixationReward,
    GPOutlierFilter,
    VergencePenalty,
)
from fixrl.transforms.detection_change import CAMERA_JOINTS

SIZE, STEPS, N_GP = 48, 8, 10


def _actions(n: int, seed: int = 0) -> np.ndarray:
    """Actions in the task's [-1, 1] box."""
    return np.random.default_rng(seed).uniform(-1, 1, (n, 3)).astype(np.float32)


def _radians(action: np.ndarray, task) -> torch.Tensor:
    """The Delta q a unit action stands for, as the task computes it."""
    bound = task.sim.config.max_step_rad
    return torch.from_numpy((action.astype(float) * bound).astype(np.float32))


def _compare(task: StereoFixationTask, reference: TransformedEnv, n_steps: int):
    """Step both on the same states and actions; returns the (gym, TorchRL) rewards,
    inlier decisions and e_p, episode after episode (both reset at truncation)."""
    _, info = task.reset(seed=5)
    reference.base_env.set_generator_state(task.np_random.bit_generator.state)
    td = reference.reset()
    assert info["fixation_error_px"] == td.get(keys.FIXATION_ERROR_PX).item()
    rows = []
    for action in _actions(n_steps):
        _, reward, _, truncated, info = task.step(action)
        td.set(keys.ACTION, _radians(action, task))
        td = reference.step(td)
        nxt = td.get("next")
        rows.append(
            (
                (reward, info.get("inlier"), info["fixation_error_px"]),
                (
                    nxt.get(keys.REWARD).item(),
                    nxt.get(keys.INLIER).item() if keys.INLIER in nxt.keys() else None,
                    nxt.get(keys.FIXATION_ERROR_PX).item(),
                ),
            )
        )
        td = step_mdp(td)
        if truncated:
            task.reset()
            td = reference.reset()
    return rows


def test_supervised_reward_equals_the_transforms():
    """reward="supervised" gives, state by state, the number of
    FixationReward.supervised() + VergencePenalty() on the TorchRL env."""
    task = StereoFixationTask("train", image_size=SIZE, max_steps=STEPS)
    reference = TransformedEnv(
        StereoFixationEnv("train", image_size=SIZE, max_steps=STEPS),
        Compose(FixationReward.supervised(), VergencePenalty()),
    )
    rows = _compare(task, reference, 2 * STEPS + 3)
    task.close()
    reference.close()
    gym_rows, torchrl_rows = zip(*rows, strict=True)
    assert gym_rows == torchrl_rows
    assert len({r[0] for r in gym_rows}) > 5  # the reward varies, it is not a constant


def test_reward_terms_add_up_in_info():
    """info's reward_left + reward_right + reward_vergence is the step's reward."""
    env = gymnasium.make(GYM_ID, image_size=SIZE, max_steps=STEPS)
    env.reset(seed=2)
    for action in _actions(STEPS, seed=1):
        _, reward, terminated, _, info = env.step(action)
        terms = info["reward_left"] + info["reward_right"] + info["reward_vergence"]
        assert reward == pytest.approx(terms, abs=1e-6) and not terminated
        assert -2.5 <= reward <= 2.0
    env.close()


def test_bad_options_name_the_value_and_choices():
    """A bad reward or detector_input names the value and the choices."""
    with pytest.raises(ValueError, match=r"reward must be one of .*'weak'.*'magic'"):
        gymnasium.make(GYM_ID, reward="magic")
    with pytest.raises(ValueError, match=r"detector_input must be one of .*'ir'"):
        StereoFixationTask(reward="weak", detector_input="ir")
    with pytest.raises(ValueError, match=r"image_size must be in \[16, inf\), got 4"):
        StereoFixationTask(image_size=4)
    with pytest.raises(ValueError, match="n_gp must be"):
        StereoFixationTask(n_gp=0)


def test_none_reward_is_the_bare_world():
    """reward="none" gives 0 and no reward terms, only the privileged truth."""
    env = StereoFixationTask(reward="none", image_size=SIZE, max_steps=2)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    env.close()
    assert reward == 0.0 and "reward_left" not in info
    assert info["fixation_error_px"] > 0


def test_a_reset_seed_gives_the_learners_env_the_same_episode():
    """gymnasium's reset(seed=s) and the TorchRL env's set_seed(s) draw the same
    object, placement and sensor noise: what examples/sb3_supervised.py relies on to
    run SB3 and fixrl policies on the same placements."""
    scene = SceneConfig(noise_std=2.0)
    task = StereoFixationTask(
        "test", reward="none", image_size=SIZE, max_steps=2, scene=scene
    )
    env = StereoFixationEnv(object_set="test", image_size=SIZE, scene=scene)
    try:
        firsts = []
        for seed in (3, 100_001):
            obs, info = task.reset(seed=seed)
            env.set_seed(seed, static_seed=True)
            td = env.reset()
            sim = task.torchrl_env.base_env.sim
            assert env.sim.object_index == sim.object_index
            assert float(td.get(keys.FIXATION_ERROR_PX)) == pytest.approx(
                info["fixation_error_px"], abs=1e-4
            )
            left = td.get(keys.PIXELS_LEFT).numpy()
            np.testing.assert_array_equal(left, obs[keys.PIXELS_LEFT])
            firsts.append(info["fixation_error_px"])
        assert firsts[0] != firsts[1]
    finally:
        task.close()
        env.close()


@pytest.fixture(scope="module")
def weak_task(tmp_path_factory):
    """A weak-reward task whose tiny autoencoders it pretrained itself on first use."""
    cache = tmp_path_factory.mktemp("fixrl_cache")
    with pytest.warns(UserWarning, match="pretraining them now"):
        task = StereoFixationTask(
            "train",
            reward="weak",
            image_size=SIZE,
            max_steps=STEPS,
            cache=cache,
            ae_grid=6,
            ae_epochs=2,
            n_gp=N_GP,
        )
    yield task, cache
    task.close()


def test_weak_reward_and_filter_equal_the_transforms(weak_task):
    """reward="weak" gives the reward of the TorchRL detection + eqs. 7-8 + vergence
    stack and the GP filter's inlier decisions, before and after its fit."""
    task, cache = weak_task
    base = StereoFixationEnv("train", image_size=SIZE, max_steps=STEPS)
    aes = load_autoencoders(base.sim.scene_hash(), cache)
    reference = TransformedEnv(
        base,
        Compose(
            DownsampleGray(size=aes[0].config.image_size),
            AnomalyDetection(aes),
            FixationReward(),
            VergencePenalty(),
            DetectionChange(camera_joints=CAMERA_JOINTS),
            GPOutlierFilter(n_gp=N_GP, likelihood="student_t"),
        ),
    )
    rows = _compare(task, reference, 2 * STEPS)
    reference.close()
    gym_rows, torchrl_rows = zip(*rows, strict=True)
    assert gym_rows == torchrl_rows
    assert all(isinstance(r[1], bool) for r in gym_rows)
    _, info = task.reset()
    assert info["gp_fitted"] and set(info) >= {"detection_left", "detection_change_px"}


def test_weak_task_loads_what_it_pretrained(weak_task):
    """A second weak task finds the cached autoencoders: no pretraining, same scene."""
    _, cache = weak_task
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a second pretraining would warn
        task = StereoFixationTask(
            reward="weak", image_size=SIZE, max_steps=STEPS, cache=cache
        )
    _, info = task.reset(seed=0)
    task.close()
    assert info["detection_left"].shape == (2,)
    assert np.isfinite(info["detection_left"]).all()


def test_weak_reward_with_the_colour_detector(tmp_path):
    """The recipe's default detector (rgb, denoising autoencoders, silhouette centre,
    background floor) reaches the pretraining and the detector: the task's reward
    equals DownsampleColor + the colour AnomalyDetection stack's."""
    with pytest.warns(UserWarning, match="pretraining them now"):
        task = StereoFixationTask(
            reward="weak",
            detector_input="rgb",
            ae_occluders=0.5,
            detector_center="silhouette",
            detector_floor=True,
            image_size=SIZE,
            max_steps=STEPS,
            cache=tmp_path,
            ae_grid=4,
            ae_epochs=1,
            gp_filter=False,
        )
    base = StereoFixationEnv("train", image_size=SIZE, max_steps=STEPS)
    variant = dict(detector_input="rgb", occluders=0.5)
    aes = load_autoencoders(base.sim.scene_hash(), tmp_path, **variant)
    assert aes[0].config.channels == 3
    reference = TransformedEnv(
        base,
        Compose(
            DownsampleColor(size=aes[0].config.image_size),
            AnomalyDetection(
                aes,
                center="silhouette",
                background=load_background(base.sim.scene_hash(), tmp_path, **variant),
            ),
            FixationReward(),
            VergencePenalty(),
        ),
    )
    rows = _compare(task, reference, STEPS)
    task.close()
    reference.close()
    gym_rows, torchrl_rows = zip(*rows, strict=True)
    assert gym_rows == torchrl_rows and gym_rows[0][1] is None  # no filter, no inlier


def test_make_vec_async_resets_steps_seeds_and_ends_episodes():
    """make_vec(..., "async") with 2 workers: seeded resets (worker i = seed + i),
    rewards, truncation after max_steps, then gymnasium's next-step autoreset."""
    steps = 3
    vec = gymnasium.make_vec(
        GYM_ID, num_envs=2, vectorization_mode="async", image_size=32, max_steps=steps
    )
    single = gymnasium.make(GYM_ID, image_size=32, max_steps=steps)
    try:
        obs, info = vec.reset(seed=7)
        again, _ = vec.reset(seed=7)
        other, _ = vec.reset(seed=9)
        first = [single.reset(seed=s)[0]["pixels_left"] for s in (7, 8)]
        assert np.array_equal(obs["pixels_left"], again["pixels_left"])
        assert not np.array_equal(obs["pixels_left"], other["pixels_left"])
        assert np.array_equal(obs["pixels_left"], np.stack(first))
        vec.reset(seed=7)
        for t in range(steps):
            obs, reward, terminated, truncated, info = vec.step(
                np.stack(list(_actions(2, seed=t)))
            )
            assert reward.shape == (2,) and np.isfinite(reward).all()
            assert not terminated.any() and truncated.all() == (t == steps - 1)
        terms = info["reward_left"] + info["reward_right"] + info["reward_vergence"]
        assert np.allclose(reward, terms, atol=1e-6)
        obs, reward, _, truncated, _ = vec.step(np.zeros((2, 3), dtype=np.float32))
        start = single.unwrapped.config.initial_joints
        assert np.allclose(obs["joints"], np.float32(start)) and not truncated.any()
        assert np.array_equal(reward, np.zeros(2))
    finally:
        vec.close()
        single.close()


def test_sb3_checker_and_a_few_td3_updates():
    """SB3's own env checker passes and TD3 updates on the supervised task (skipped
    without the optional ``sb3`` extra)."""
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make(GYM_ID, reward="supervised", image_size=36, max_steps=5)
    sb3_check_env(env.unwrapped, warn=True)
    model = sb3.TD3(
        "MultiInputPolicy",
        env,
        buffer_size=64,
        learning_starts=10,
        batch_size=4,
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=20)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    env.close()
    assert action.shape == (3,) and np.all(np.abs(action) <= 1.0)  # the unit box
    assert model.num_timesteps == 20


def test_unit_and_radian_action_boxes_step_the_same_world():
    """actions in [-1, 1] (default) and in radians (``action_scale="rad"``) move
    the head alike; a bad scale names the value and the choices."""
    unit = StereoFixationTask("train", image_size=SIZE, max_steps=STEPS)
    rad = StereoFixationTask(
        "train", image_size=SIZE, max_steps=STEPS, action_scale="rad"
    )
    bound = unit.sim.config.max_step_rad
    assert unit.action_space.high.tolist() == [1.0] * 3
    assert rad.action_space.high.tolist() == pytest.approx([bound] * 3)
    unit.reset(seed=4)
    rad.reset(seed=4)
    for action in _actions(STEPS, seed=3):
        a, *_ = unit.step(action)
        b, *_ = rad.step(_radians(action, unit).numpy())
        assert np.array_equal(a["joints"], b["joints"])
    unit.close()
    rad.close()
    with pytest.raises(ValueError, match=r"action_scale must be one of .*'deg'"):
        StereoFixationTask(image_size=SIZE, action_scale="deg")


LEARNER_CASES = {
    "supervised": dict(reward="supervised"),
    "weak, gray detector": dict(
        reward="filtered", detector_input="gray", detector_center="kde"
    ),
    "weak, silhouette centre": dict(
        reward="filtered", detector_input="gray", detector_center="silhouette"
    ),
    "weak, denoising autoencoders": dict(
        reward="filtered", detector_input="gray", ae_occluders=0.5
    ),
    "exact detection, impulses, median": dict(
        reward="noisy", detection="exact", impulse_rate=0.3, reward_median_window=3
    ),
}


@pytest.mark.parametrize("case", sorted(LEARNER_CASES))
def test_the_task_steps_the_learners_env(case, weak_task, monkeypatch):
    """The gymnasium task and the learner's ``build_env`` come from one builder: on
    the same seeded steps their reward and every reward term, detection and Delta Det
    in ``info`` are equal, for each learner reward case."""
    _, cache = weak_task
    monkeypatch.setenv("FIXRL_CACHE", str(cache))  # build_env's autoencoders
    # the reward stacks compared; pi's own input (the learner's error maps, which the
    # supervised task has no detector for) aside
    options = dict(image_size=SIZE, episode_steps=STEPS, detector_floor=False)
    options.update(policy_input="gray", ae_grid=6, ae_epochs=2)  # as weak_task's
    cfg = learner_config(**options, **LEARNER_CASES[case])
    learner = build_env(cfg, object_set="train", seed=5, training=True)
    task = StereoFixationTask(
        "train",
        reward="supervised" if cfg.reward == "supervised" else "weak",
        image_size=SIZE,
        max_steps=STEPS,
        cache=cache,
        gp_filter=False,
        detection=cfg.detection,
        detector_input=cfg.detector_input,
        detector_center=cfg.detector_center,
        ae_occluders=cfg.ae_occluders,
        impulse_rate=cfg.impulse_rate,
        reward_median_window=cfg.reward_median_window,
    )
    _, info = task.reset(seed=5)
    learner.base_env.set_generator_state(task.np_random.bit_generator.state)
    td = learner.reset()
    compared = 0
    for action in _actions(2 * STEPS, seed=2):
        _, reward, _, truncated, info = task.step(action)
        td.set(keys.ACTION, _radians(action, task))
        td = learner.step(td)
        nxt = td.get("next")
        assert reward == nxt.get(keys.REWARD).item()
        for name, key in INFO_KEYS.items():  # what the task copies into info
            if key in nxt.keys(True):
                theirs = nxt.get(key).numpy()
                assert np.array_equal(
                    np.asarray(info[name]).reshape(-1), theirs.reshape(-1)
                ), name
                compared += 1
        td = step_mdp(td)
        if truncated:
            task.reset()
            td = learner.reset()
    task.close()
    learner.close()
    assert compared >= 2 * STEPS * (3 if cfg.reward == "supervised" else 6)
