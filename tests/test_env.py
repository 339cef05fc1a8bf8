"""StereoFixationEnv (TorchRL): specs, seeding, reset, limits, naming, batching."""

from __future__ import annotations

import functools
import gc
import os
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
import torch
from conftest import load_study
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from fixrl import keys
from fixrl.envs import StereoFixationEnv
from fixrl.envs.scene import scene_xml

SIZE = 32  # small images keep the suite fast; geometry is tested at 200 px


@pytest.fixture
def env():
    env = StereoFixationEnv("all", seed=0, image_size=SIZE)
    yield env
    env.close()


def _rollout(env: StereoFixationEnv, steps: int = 8):
    torch.manual_seed(0)  # the random actions come from torch's global generator
    return env.rollout(steps, break_when_any_done=False)


def test_check_env_specs(env):
    """The env's outputs match its specs (TorchRL's own check)."""
    check_env_specs(env)
    assert env.observation_spec[keys.PIXELS_LEFT].shape == (SIZE, SIZE, 3)


def test_same_seed_same_rollout_other_seed_differs():
    """Same seed => identical rollout (pixels included); another seed => different."""
    runs = []
    for seed in (3, 3, 4):
        env = StereoFixationEnv("all", seed=seed, image_size=SIZE)
        runs.append(_rollout(env))
        env.close()
    assert (runs[0] == runs[1]).all()
    assert torch.equal(
        runs[0]["next", keys.PIXELS_LEFT], runs[1]["next", keys.PIXELS_LEFT]
    )
    assert not torch.equal(runs[0][keys.PIXELS_LEFT], runs[2][keys.PIXELS_LEFT])
    assert not torch.equal(runs[0][keys.PROJECTION_LEFT], runs[2][keys.PROJECTION_LEFT])


def test_set_seed_reproduces_placement(env):
    """``set_seed`` restarts the env's generator: the same objects come back."""
    env.set_seed(11)
    first = [env.reset()[keys.PROJECTION_RIGHT] for _ in range(3)]
    env.set_seed(11)
    second = [env.reset()[keys.PROJECTION_RIGHT] for _ in range(3)]
    assert all(torch.equal(a, b) for a, b in zip(first, second, strict=True))


def test_reset_restores_s0(env):
    """After some steps, reset puts the head back at s_0 (Algorithm 1, line 6)."""
    s0 = torch.tensor(env.config.initial_joints, dtype=torch.float32)
    td = env.reset()
    for _ in range(5):
        td = env.step(td.set("action", env.action_spec.high.clone()))["next"]
    assert not torch.allclose(td[keys.JOINTS], s0)
    assert torch.allclose(env.reset()[keys.JOINTS], s0)


def test_joint_limits_clamp(env):
    """Large actions are bounded per step and the joints stop at their limits."""
    td = env.reset()
    q0 = td[keys.JOINTS].clone()
    td = env.step(td.set("action", torch.full((3,), 5.0)))["next"]
    step = env.config.max_step_rad
    assert torch.allclose(td[keys.JOINTS] - q0, torch.full((3,), step), atol=1e-6)
    for _ in range(40):
        td = env.step(td.set("action", torch.full((3,), 5.0)))["next"]
    high = torch.as_tensor(env.sim.joint_high, dtype=torch.float32)
    assert torch.equal(td[keys.JOINTS], high)
    low = torch.as_tensor(env.sim.joint_low, dtype=torch.float32)
    assert torch.equal(
        torch.as_tensor(env.set_joints([-9, -9, -9]), dtype=torch.float32), low
    )


def test_every_mjcf_element_named():
    """Every body, joint, geom, camera, light, material, texture and mesh has a name."""
    root = ET.fromstring(scene_xml())
    tags = ("body", "joint", "geom", "camera", "light", "material", "texture", "mesh")
    unnamed = [e.tag for tag in tags for e in root.iter(tag) if not e.get("name")]
    assert unnamed == []
    env = StereoFixationEnv("all", image_size=SIZE)  # compiled, objects included
    model = env.sim.model
    kinds = {
        mujoco.mjtObj.mjOBJ_BODY: model.nbody,
        mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
        mujoco.mjtObj.mjOBJ_GEOM: model.ngeom,
        mujoco.mjtObj.mjOBJ_CAMERA: model.ncam,
        mujoco.mjtObj.mjOBJ_LIGHT: model.nlight,
        mujoco.mjtObj.mjOBJ_MATERIAL: model.nmat,
        mujoco.mjtObj.mjOBJ_TEXTURE: model.ntex,
        mujoco.mjtObj.mjOBJ_MESH: model.nmesh,
    }
    missing = [
        (kind, i)
        for kind, n in kinds.items()
        for i in range(n)
        if not mujoco.mj_id2name(model, kind, i)
    ]
    env.close()
    assert missing == []
    assert model.nmesh >= 2  # the test set's cone and torus


def test_pixels_uint8_and_not_constant(env):
    """Both images are uint8 H x W x 3 and show a scene, not a flat colour."""
    td = env.reset()
    for key in (keys.PIXELS_LEFT, keys.PIXELS_RIGHT):
        pixels = td[key]
        assert pixels.dtype == torch.uint8 and pixels.shape == (SIZE, SIZE, 3)
        assert pixels.float().std() > 5.0


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_action_raises(env, bad):
    """A NaN or infinite action fails loudly instead of being clamped."""
    td = env.reset()
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(td.set("action", torch.tensor([0.0, bad, 0.0])))
    assert torch.allclose(
        env.reset()[keys.JOINTS],
        torch.tensor(env.config.initial_joints, dtype=torch.float32),
    )


def test_truncated_after_max_steps():
    """Episodes end as truncated (never terminated) after max_steps = N_eps."""
    env = StereoFixationEnv("train", seed=0, image_size=SIZE, max_steps=5)
    data = env.rollout(50, break_when_any_done=True)
    env.close()
    assert data.shape == (5,)
    assert data["next", "truncated"].squeeze(-1).tolist() == [False] * 4 + [True]
    assert not data["next", "terminated"].any()
    assert torch.equal(data["next", "done"], data["next", "truncated"])


def test_privileged_truth_matches_sim(env):
    """The truth keys hold the simulator's e_p (eq. 11) and projections."""
    td = env.reset()
    assert td[keys.FIXATION_ERROR_PX].item() == pytest.approx(
        env.fixation_error_px(), abs=1e-4
    )
    assert td[keys.IN_VIEW_LEFT].item() and td[keys.IN_VIEW_RIGHT].item()
    per_camera = env.object_to_center_px()
    assert per_camera.mean() == pytest.approx(env.fixation_error_px())


def test_empty_table_has_no_object():
    """The empty-table mode shows no object: NaN projections, images still vary."""
    env = StereoFixationEnv("train", seed=0, image_size=SIZE, empty_table=True)
    td = env.reset()
    env.close()
    assert torch.isnan(td[keys.PROJECTION_LEFT]).all()
    assert not td[keys.IN_VIEW_LEFT].item()
    assert td[keys.PIXELS_LEFT].float().std() > 5.0


def moved(e: StereoFixationEnv) -> bool:
    """The env's left image changes when its joints move (a frozen one does not)."""
    e.set_joints(np.zeros(3))
    first = e.sim.render()[0].copy()
    e.set_joints(np.array([0.2, 0.2, 0.1]))
    return not np.array_equal(first, e.sim.render()[0])


def test_closing_one_env_leaves_another_rendering(env):
    """An env closed beside another (the greedy curve's, rebuilt at a scene change,
    beside the training env) frees its own GL resources only: the other still
    renders what its cameras see (before the fix its images froze)."""
    other = StereoFixationEnv("train", seed=1, image_size=SIZE)
    other.reset()
    env.reset()  # env renders last: its GL context is the current one
    other.close()
    assert moved(env)
    third = StereoFixationEnv("train", seed=2, image_size=SIZE)
    third.reset()
    assert moved(third) and moved(env)
    third.close()


@pytest.mark.parametrize("collect", ["refcount", "cycle"])
def test_an_env_dropped_unclosed_leaves_another_rendering(env, collect):
    """An env that is never closed frees its GL resources in its own context when
    the garbage collector takes it, whenever that is (CI once saw a training run's
    images freeze when a previous test's unclosed env was collected during it): the
    env that rendered last still renders what its cameras see, and its context
    is the current one again (EGL)."""
    other = StereoFixationEnv("train", seed=1, image_size=SIZE)
    other.reset()
    if collect == "cycle":  # as a TorchRL env inside transforms: freed by gc only
        other.cycle = other
    env.reset()  # env renders last: its GL context is the current one
    del other
    gc.collect()
    if os.environ.get("MUJOCO_GL") == "egl":
        from mujoco.egl import EGL

        current = EGL.eglGetCurrentContext()
        assert current and current.address == env.sim._renderer._gl._context.address
    assert moved(env)


def test_parked_objects_leave_the_empty_table(env):
    """park_objects takes the object off the table: at fixation the object covers
    part of the image (studies/object_footprint.py's measure), and after parking the
    image equals the empty table's at the same pose."""
    footprint = load_study("object_footprint").footprint
    env.reset()
    env.set_joints(env.sim.oracle_joints())
    assert 0 < footprint(env, 16, 10) < 0.2
    assert env.sim.object_index is None and footprint(env, 16, 10) == 0.0
    empty = StereoFixationEnv("train", seed=0, image_size=SIZE, empty_table=True)
    empty.reset()
    empty.set_joints(env.sim.joints)
    assert np.array_equal(empty.sim.render()[0], env.sim.render()[0])
    empty.close()


def test_a_silhouette_centres_where_its_outline_is_symmetric():
    """studies/mask_centroid.py's offset, at exact fixation in the 200 x 200 frame: a
    sphere's covered pixels centre on its centre's projection; a standing cylinder's
    lie above it in the image (its top face shows, its foot is hidden), the bias a
    label-free detector cannot remove."""
    offsets = load_study("mask_centroid").mask_offsets
    env = StereoFixationEnv("train", seed=0)
    names = [obj.name for obj in env.sim.objects]
    found = {}
    for name in ("orange_sphere", "yellow_cylinder"):
        env.reset()
        env.sim.place_object(np.random.default_rng(1), names.index(name))
        env.set_joints(env.sim.oracle_joints())
        found[name] = offsets(env, 10)
        assert env.sim.object_index is None  # parked after the second render
    env.close()
    assert np.linalg.norm(found["orange_sphere"], axis=1).max() < 0.3
    assert (found["yellow_cylinder"][:, 1] < -0.5).all()  # v grows downwards


def test_serial_env():
    """Two envs in a SerialEnv step as a batch of 2 with distinct objects."""
    make = functools.partial(StereoFixationEnv, "all", image_size=SIZE)
    env = SerialEnv(
        2, [functools.partial(make, seed=1), functools.partial(make, seed=2)]
    )
    data = env.rollout(3)
    env.close()
    assert data.shape == (2, 3)
    assert not torch.equal(
        data[0, 0][keys.PROJECTION_LEFT], data[1, 0][keys.PROJECTION_LEFT]
    )


def test_parallel_env():
    """Two spawned workers (one renderer each, created lazily) roll out a batch of 2."""
    make = functools.partial(StereoFixationEnv, "all", image_size=SIZE)
    env = ParallelEnv(
        2, [functools.partial(make, seed=1), functools.partial(make, seed=2)]
    )
    try:
        data = env.rollout(3)
    finally:
        env.close()
    assert data.shape == (2, 3)
    assert data["next", keys.PIXELS_LEFT].dtype == torch.uint8
    assert np.isfinite(data["next", keys.FIXATION_ERROR_PX].numpy()).all()
