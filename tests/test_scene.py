"""Scene variation (beyond the paper): default unchanged, options, schedule, resume."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math

import gymnasium
import mujoco
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from fixrl import keys
from fixrl.assets import asset_path
from fixrl.envs import (
    GymStereoFixationEnv,
    HeadConfig,
    SceneChange,
    SceneConfig,
    StereoFixationEnv,
    StereoHeadSim,
    load_object_set,
)
from fixrl.envs.clutter import CLUTTER_PLACES, MAX_FOOTPRINT_M, load_distractors
from fixrl.envs.render import MultiCameraRenderer
from fixrl.envs.scene import build_model
from fixrl.envs.scene_variation import check_scene_changes, light_colour
from fixrl.envs.simulator import CAMERAS
from fixrl.gym_task import StereoFixationTask
from fixrl.pretrain import PretrainConfig, load_autoencoders, load_background, pretrain
from fixrl.pretrain.data import GridSpec, database_key
from fixrl.transforms.background import FILE as BACKGROUND_FILE

SIZE = 32
# the hashes and a database key of the paper scene before scene variation existed:
# equal, so existing autoencoder and database caches stay valid
PAPER_HASH = {32: "222a854070c4c0ac", 200: "75715b3db6398dd2"}
PAPER_DATABASE_KEY = "28ff26815cfc91ac"  # GridSpec() on the 200 px scene
STILL = np.zeros(3, dtype=np.float32)


def _empty(scene: SceneConfig | None = None, size: int = SIZE) -> np.ndarray:
    """Both empty-table views at s_0, stacked (2, H, W, 3)."""
    sim = StereoHeadSim("train", HeadConfig(image_size=size), True, scene=scene)
    frames = np.stack(sim.render())
    sim.close()
    return frames


def _centre(frames: np.ndarray) -> np.ndarray:
    """Mean RGB of the central eighth of both views: the tabletop at s_0."""
    s = frames.shape[1]
    return frames[:, 3 * s // 8 : 5 * s // 8, 3 * s // 8 : 5 * s // 8].mean((0, 1, 2))


def _steps(env: StereoFixationEnv, n: int, action=STILL) -> list:
    """Pixels and scene version of ``n`` steps from a reset, one action repeated."""
    td, out = env.reset(), []
    for _ in range(n):
        td.set(keys.ACTION, torch.as_tensor(action))
        td = env.step(td)["next"]
        out.append((td[keys.PIXELS_LEFT].clone(), int(td[keys.SCENE_VERSION])))
    return out


def test_default_scene_is_the_paper_scene():
    """No scene, SceneConfig() and the bare compiled model render identical frames,
    and the scene hash and database key are those of the paper scene."""
    frames = []
    for scene in (None, SceneConfig()):
        sim = StereoHeadSim("all", HeadConfig(image_size=SIZE), scene=scene)
        sim.place_object(np.random.default_rng(1))
        frames.append(np.stack(sim.render()))
        assert sim.scene_hash() == PAPER_HASH[SIZE]
    model = build_model(sim.objects)  # the model as the scene file makes it
    data = mujoco.MjData(model)
    data.qpos[:], data.mocap_pos[:] = sim.data.qpos, sim.data.mocap_pos
    data.mocap_quat[:] = sim.data.mocap_quat
    model.geom_group[:] = sim.model.geom_group  # the object shown
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    renderer = MultiCameraRenderer(model, CAMERAS, SIZE)
    frames.append(np.stack(renderer.render(data)))
    renderer.close()
    sim.close()
    assert np.array_equal(frames[0], frames[1])
    assert np.array_equal(frames[0], frames[2])
    paper = StereoHeadSim("train", empty_table=True)  # 200 px, nothing rendered
    assert paper.scene_hash() == PAPER_HASH[200]
    assert database_key(paper.scene_hash(), GridSpec()) == PAPER_DATABASE_KEY


def test_check_env_specs_with_a_scene():
    """A varied scene with a schedule keeps the specs; the version key is in them."""
    env = StereoFixationEnv(
        "train",
        seed=0,
        image_size=SIZE,
        scene=SceneConfig(distractors=3, noise_std=2, table="checker"),
        scene_changes=[SceneChange(2, {"light_temperature_k": 3000})],
    )
    check_env_specs(env, seed=0)
    assert env.observation_spec[keys.SCENE_VERSION].shape == (1,)
    env.close()


def test_same_seed_same_scene_other_seed_differs():
    """clutter_seed and the env seed (noise) reproduce their frames; others differ,
    and the noise never moves the objects."""
    a, b, c = (_empty(SceneConfig(distractors=6, clutter_seed=s)) for s in (1, 1, 2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    runs = {}
    for seed, std in ((7, 8.0), (7, 8.0), (8, 8.0), (7, 0.0)):
        env = StereoFixationEnv(
            "train", seed=seed, image_size=SIZE, scene=SceneConfig(noise_std=std)
        )
        td = env.reset()
        runs.setdefault((seed, std), []).append(
            (td[keys.PIXELS_LEFT], td[keys.PROJECTION_LEFT])
        )
        env.close()
    (first, proj), (again, _) = runs[(7, 8.0)]
    assert torch.equal(first, again)
    assert not torch.equal(first, runs[(8, 8.0)][0][0])
    clean, clean_proj = runs[(7, 0.0)][0]
    assert torch.equal(proj, clean_proj)  # same placement with and without noise
    spread = (first.float() - clean.float()).std().item()
    assert 5 < spread < 11  # about the std, less what clipping at 0/255 removes


def test_lights_scale_tilt_and_tint():
    """Intensity scales the brightness, tilting the ceiling light darkens the table,
    a low colour temperature casts red and a high one blue."""
    base = _centre(_empty())
    assert _centre(_empty(SceneConfig(light_intensity=0.5))).sum() < base.sum()
    assert _centre(_empty(SceneConfig(light_intensity=1.5))).sum() > base.sum()
    tilted = SceneConfig(light_elevation_deg=60)
    assert _centre(_empty(tilted)).sum() < base.sum()
    turned = dataclasses.replace(tilted, light_azimuth_deg=90)
    assert not np.array_equal(_empty(tilted), _empty(turned))
    warm = _centre(_empty(SceneConfig(light_temperature_k=2500)))
    cool = _centre(_empty(SceneConfig(light_temperature_k=12000)))
    assert warm[0] / warm[2] > base[0] / base[2] > cool[0] / cool[2]
    assert np.allclose(light_colour(6500), 1.0) and np.all(light_colour(None) == 1)


def test_table_looks_recolour_the_tabletop():
    """Each table look changes the tabletop's pixels the way it says."""
    base = _centre(_empty())
    green = _centre(_empty(SceneConfig(table="0.1,0.6,0.1")))
    assert green[1] > 1.5 * green[0] and green[1] > 1.5 * green[2]
    assert _centre(_empty(SceneConfig(table="dark_wood"))).sum() < 0.7 * base.sum()
    spread = [  # per channel, over the tabletop's pixels
        _empty(scene, 64)[:, 24:40, 24:40].std((0, 1, 2)).mean()
        for scene in (SceneConfig(table="checker"), None)
    ]
    assert spread[0] > 20 > 2 > spread[1]
    assert SceneConfig(table=[0.1, 0.6, 0.1]) == SceneConfig(table="0.1,0.6,0.1")


def test_distractors_are_part_of_the_empty_table():
    """Distractors show on the empty table, and change its hash and database key
    (GridSpec carries the scene, also through a checkpoint's dict)."""
    scene = SceneConfig(distractors=10)
    assert np.abs(_empty(scene).astype(int) - _empty()).sum() > 1000
    sim = StereoHeadSim("train", HeadConfig(image_size=SIZE), True, scene=scene)
    assert sim.scene_hash() != PAPER_HASH[SIZE]
    spec = GridSpec(image_size=SIZE, scene=scene)
    assert GridSpec(**dataclasses.asdict(spec)) == spec
    key = database_key(sim.scene_hash(), spec)
    assert key != database_key(PAPER_HASH[SIZE], GridSpec(image_size=SIZE))
    sim.close()


def test_pretraining_renders_and_keys_the_scene(tmp_path):
    """A GridSpec with a scene pretrains autoencoders under that scene's hash, and
    their background floor is rebuilt from the scene the checkpoint names."""
    scene = SceneConfig(distractors=3, table=(0.3, 0.4, 0.5))
    grid = GridSpec(n_pan=3, n_tilt=3, image_size=SIZE, gray_size=16, scene=scene)
    summary = pretrain(
        PretrainConfig(grid=grid, cache=tmp_path, epochs=1, progress=False)
    )
    sim = StereoHeadSim("train", HeadConfig(image_size=SIZE), True, scene=scene)
    assert summary["scene_hash"] == sim.scene_hash() != PAPER_HASH[SIZE]
    load_autoencoders(sim.scene_hash(), tmp_path)
    (tmp_path / "autoencoders" / sim.scene_hash() / BACKGROUND_FILE).unlink()
    assert load_background(sim.scene_hash(), tmp_path) is not None
    sim.close()


def test_clutter_places_and_distractor_set():
    """Every place is on the table, outside the target region, seen by both cameras
    at s_0, and apart from the others; the set shares no shape, colour word or name
    with the targets, and no colour within 0.3 of theirs."""
    sim = StereoHeadSim("train", empty_table=True)
    cfg = sim.config
    for x, y in CLUTTER_PLACES:
        assert abs(x) + MAX_FOOTPRINT_M <= 0.45 and 0.25 <= y - MAX_FOOTPRINT_M
        assert y + MAX_FOOTPRINT_M <= 0.95
        inside = cfg.region_x[0] < x < cfg.region_x[1]
        assert not (inside and cfg.region_y[0] < y < cfg.region_y[1])
        for uv, seen in sim.project(np.array([x, y, sim._table_top_z + 0.02])):
            assert seen and min(*uv, *(200 - uv)) > 8
    for p, q in itertools.combinations(CLUTTER_PLACES, 2):
        assert math.dist(p, q) >= 2 * MAX_FOOTPRINT_M + 0.04
    targets, clutter = load_object_set("all"), load_distractors()
    assert len(clutter) >= 8
    assert not {o.shape for o in targets} & {o.shape for o in clutter}
    words = {o.name.split("_")[0] for o in targets}
    assert not words & {o.name.split("_")[0] for o in clutter}
    colours = np.array([o.color for o in targets])
    assert min(np.linalg.norm(colours - o.color, axis=1).min() for o in clutter) > 0.3
    data = json.loads(asset_path("objects/distractors.json").read_text())
    assert len(data["objects"]) == len(clutter)


def test_scheduled_changes_come_at_their_steps():
    """Light, table and clutter changes show first in the observation of their
    at_step (steps counted across episodes), and the version key counts them."""
    changes = (
        SceneChange(3, {"light_intensity": 0.3}),
        SceneChange(5, {"table": "checker", "distractors": 4}),
    )
    base = StereoFixationEnv("train", seed=2, image_size=SIZE, max_steps=4)
    env = StereoFixationEnv(
        "train", seed=2, image_size=SIZE, max_steps=4, scene_changes=changes
    )
    assert env.observation_spec[keys.SCENE_VERSION].dtype == torch.int64
    steps = [_steps(e, 4) + _steps(e, 2) for e in (base, env)]
    assert [v for _, v in steps[1]] == [0, 0, 1, 1, 2, 2]
    assert [v for _, v in steps[0]] == [0] * 6
    same = [torch.equal(a, b) for (a, _), (b, _) in zip(*steps, strict=True)]
    assert same == [True, True, False, False, False, False]
    assert steps[1][2][0].float().mean() < 0.5 * steps[0][2][0].float().mean()
    assert env.reset()[keys.SCENE_VERSION].item() == 2
    assert env.scene_state()["steps"] == 6
    base.close()
    env.close()


def test_resume_replays_scene_and_noise():
    """A fresh env given a run's episode_rng_state and episode_scene_state replays
    that episode and the following ones exactly, changes and noise included."""

    def make():
        return StereoFixationEnv(
            "train",
            seed=4,
            image_size=SIZE,
            max_steps=3,
            scene=SceneConfig(noise_std=6, distractors=2),
            scene_changes=[(4, {"clutter_seed": 9}), (7, {"light_intensity": 0.6})],
        )

    run = make()
    _steps(run, 3)
    later = _steps(run, 3)  # the episode a checkpoint would replay
    saved = (run.episode_rng_state, run.episode_scene_state)
    later += _steps(run, 3)
    resumed = make()
    resumed.set_generator_state(saved[0])
    resumed.set_scene_state(saved[1])
    again = _steps(resumed, 3) + _steps(resumed, 3)
    assert [v for _, v in later] == [v for _, v in again] == [1, 1, 1, 2, 2, 2]
    assert all(torch.equal(a, b) for (a, _), (b, _) in zip(later, again, strict=True))
    with pytest.raises(ValueError, match="resume with the scene_changes"):
        StereoFixationEnv(image_size=SIZE).set_scene_state(run.scene_state())
    run.close()
    resumed.close()


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (
            lambda: SceneConfig(light_intensity=-1),
            ["light_intensity", "-1", "[0, inf)"],
        ),
        (lambda: SceneConfig(light_temperature_k=500), ["500", "[1500, 15000]"]),
        (lambda: SceneConfig(table="marble"), ["table", "'marble'", "dark_wood"]),
        (lambda: SceneConfig(table=(1, 2, 3)), ["table", "(1.0, 2.0, 3.0)", "[0, 1]"]),
        (lambda: SceneConfig(distractors=11), ["distractors", "11", "at most 10"]),
        (lambda: SceneChange(5, {"brightness": 2}), ["brightness", "light_intensity"]),
        (lambda: SceneChange(-1, {"table": "checker"}), ["at_step", "-1", ">= 0"]),
        (
            lambda: check_scene_changes(
                [SceneChange(10, {"noise_std": 1}), SceneChange(5, {"noise_std": 2})]
            ),
            ["[10, 5]", "sort them"],
        ),
        (
            lambda: StereoHeadSim(scene_changes=[SceneChange(3, {"noise_std": -2})]),
            ["scene_changes[0]", "at_step=3", "noise_std", "-2"],
        ),
    ],
)
def test_bad_options_fail_clearly(make, words):
    """A bad option fails at once, naming the option, the value and what it must be."""
    with pytest.raises(ValueError) as err:
        make()
    assert all(w in str(err.value) for w in words), str(err.value)


def test_gym_task_and_gym_env_take_the_scene(tmp_path):
    """The gymnasium task and env take scene= and scene_changes= (dicts and pairs
    too), report the version in info, seed the noise, and refuse bad options."""
    make = {"image_size": SIZE, "max_steps": 5, "scene": {"noise_std": 4.0}}
    task = gymnasium.make(
        "fixrl/StereoFixation-v0", **make, scene_changes=[(2, {"table": "dark_wood"})]
    )
    first, info = task.reset(seed=1)
    assert info["scene_version"] == 0
    versions = [task.step(task.action_space.sample())[-1]["scene_version"]]
    versions.append(task.step(task.action_space.sample())[-1]["scene_version"])
    assert versions == [0, 1]
    task.close()
    task = gymnasium.make("fixrl/StereoFixation-v0", **make)  # the same noise
    assert np.array_equal(first["pixels_left"], task.reset(seed=1)[0]["pixels_left"])
    other = task.reset(seed=2)[0]["pixels_left"]
    assert not np.array_equal(first["pixels_left"], other)
    task.close()
    env = GymStereoFixationEnv(
        image_size=SIZE, scene_changes=[SceneChange(1, {"light_intensity": 0})]
    )
    env.reset(seed=0)
    obs, *_, info = env.step(STILL)
    assert info["scene_version"] == 1 and obs["pixels_left"].max() == 0
    env.close()
    with pytest.raises(ValueError, match="brightness"):
        StereoFixationTask(image_size=SIZE, scene={"brightness": 2})
    with pytest.raises(ValueError, match="sort them"):
        StereoFixationTask(
            image_size=SIZE,
            scene_changes=[(3, {"noise_std": 1}), (1, {"noise_std": 2})],
        )


def test_the_weak_task_pretrains_on_its_own_scene(tmp_path):
    """On a cluttered scene the weak reward's autoencoders are pretrained on that
    scene's empty table (its distractors in it), cached under its own hash."""
    scene = {"distractors": 2}
    task = StereoFixationTask(
        image_size=SIZE, reward="weak", scene=scene, cache=tmp_path, ae_grid=3,
        ae_epochs=1, detector_floor=False,
    )  # fmt: skip
    cached = {p.name for p in (tmp_path / "autoencoders").iterdir()}
    assert cached == {task.sim.scene_hash()} and PAPER_HASH[SIZE] not in cached
    task.reset(seed=0)
    task.step(task.action_space.sample())
    task.close()
