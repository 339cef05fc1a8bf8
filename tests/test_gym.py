"""The gymnasium adapters: env checker, registration, seeding, truncation, info."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fixrl.envs import GYM_ID, GymStereoFixationEnv
from fixrl.gym_task import StereoFixationTask

SIZE = 32


def test_check_env():
    """gymnasium's own env checker passes (spaces, seeding, determinism, render)."""
    # made from the registry so that the checker can also try the other render modes
    env = gymnasium.make(
        GYM_ID, object_set="all", image_size=SIZE, render_mode="rgb_array"
    ).unwrapped
    check_env(env, skip_render_check=False)
    frame = env.render()
    env.close()
    assert frame.shape == (SIZE, 2 * SIZE, 3) and frame.dtype == np.uint8


@pytest.mark.filterwarnings("ignore:.*alternative render modes")
def test_check_env_bare_world():
    """The reward-free ``GymStereoFixationEnv`` passes the env checker too."""
    env = GymStereoFixationEnv("all", image_size=SIZE, render_mode="rgb_array")
    check_env(env, skip_render_check=False)
    env.close()
    assert env.render().shape == (SIZE, 2 * SIZE, 3)


def test_registered_id_makes_env():
    """``gymnasium.make("fixrl/StereoFixation-v0")`` builds the task (supervised reward
    by default) with kwargs; its spaces are the bare world's."""
    assert GYM_ID == "fixrl/StereoFixation-v0" and GYM_ID in gymnasium.registry
    env = gymnasium.make(GYM_ID, image_size=SIZE, max_steps=4)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert isinstance(env.unwrapped, StereoFixationTask)
    assert env.unwrapped.reward == "supervised"
    bare = GymStereoFixationEnv("train", image_size=SIZE)
    assert env.observation_space == bare.observation_space
    assert env.action_space == bare.action_space
    bare.close()
    steps, truncated, rewards = 0, False, []
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        rewards.append(reward)
        assert not terminated and -2.5 <= reward <= 2.0
    env.close()
    assert steps == 4 and len(set(rewards)) > 1


def test_reset_seed_reproduces_and_differs():
    """reset(seed=s) gives the same first observation; another seed differs."""
    env = GymStereoFixationEnv("all", image_size=SIZE)
    first = [env.reset(seed=s)[0]["pixels_left"] for s in (1, 1, 2)]
    env.close()
    assert np.array_equal(first[0], first[1])
    assert not np.array_equal(first[0], first[2])


def test_info_is_privileged_truth():
    """info carries e_p (eq. 11) and projections, equal to the simulator's."""
    env = GymStereoFixationEnv("train", image_size=SIZE)
    _, info = env.reset(seed=3)
    assert info["fixation_error_px"] == pytest.approx(env.sim.fixation_error_px())
    assert info["in_view_left"] and info["in_view_right"]
    env.sim.set_joints(env.sim.oracle_joints())
    _, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    env.close()
    assert info["fixation_error_px"] < 1e-6


def test_non_finite_action_raises():
    """A NaN action fails with a clear ValueError, not a silent clamp."""
    env = GymStereoFixationEnv("train", image_size=SIZE)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0], dtype=np.float32))
    env.close()
    assert env.config.max_steps == 35


def test_both_gymnasium_envs_take_object_scales():
    """``object_scales=`` reaches the simulator of both adapters: each object at
    each scale, drawn among them on reset."""
    for make in (GymStereoFixationEnv, StereoFixationTask):
        env = make("train", image_size=SIZE, object_scales=(0.5, 1.0))
        names = [o.name for o in env.sim.objects]
        seen = set()
        for seed in range(12):
            env.reset(seed=seed)
            seen.add(env.sim.objects[env.sim.object_index].name)
        env.close()
        assert len(names) == 18 and "white_sphere_x50" in names
        assert any(n.endswith("_x50") for n in seen)
