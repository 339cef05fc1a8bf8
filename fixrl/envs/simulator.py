"""The stereo head world (paper SII-B, SIII-A), framework-free.

``StereoHeadSim`` owns the MuJoCo model, the object placement, the joint limits,
the privileged ground truth and the scene (``SceneConfig``: lights, table, clutter,
sensor noise, and its scheduled changes; beyond the paper, default = the paper's).
``StereoFixationEnv`` (TorchRL) and ``GymStereoFixationEnv`` (gymnasium) are thin
adapters around it.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from fixrl.constants import EPISODE_STEPS, FULL_IMAGE_SIZE, MAX_STEP_RAD
from fixrl.envs import geometry
from fixrl.envs.clutter import load_distractors
from fixrl.envs.objects import ObjectSpec, at_scales, load_object_set
from fixrl.envs.render import MultiCameraRenderer
from fixrl.envs.scene import (
    OBJECT_GROUP,
    PARKED_POSITION,
    VISIBLE_GROUP,
    build_model,
    scene_hash,
)
from fixrl.envs.scene_editor import SceneEditor, table_assets
from fixrl.envs.scene_variation import (
    SceneChange,
    SceneConfig,
    SceneSchedule,
    add_sensor_noise,
    noise_generator,
)

CAMERAS = ("left_camera", "right_camera")
JOINT_NAMES = ("left_pan", "right_pan", "tilt")  # q = (J1, J2, J3), Fig. 2


def fixation_error(uv_left: np.ndarray, uv_right: np.ndarray) -> float:
    """e_p (eq. 11) of two projections given in the 200 x 200 frame."""
    centre = FULL_IMAGE_SIZE / 2
    return float(
        (
            math.hypot(uv_left[0] - centre, uv_left[1] - centre)
            + math.hypot(uv_right[0] - centre, uv_right[1] - centre)
        )
        / 2
    )


@dataclass(frozen=True)
class HeadConfig:
    """Task parameters of the world; defaults are the paper's where it gives them."""

    max_steps: int = EPISODE_STEPS
    """N_eps: iterations per episode (Table I)."""
    image_size: int = FULL_IMAGE_SIZE
    """Side of the square camera images in pixels (200 in the paper)."""
    max_step_rad: float = MAX_STEP_RAD
    """Bound of each action component |Delta J_i| (rad); not given in the paper."""
    initial_joints: tuple[float, float, float] = (0.0, 0.0, 0.7854)
    """s_0: both pans straight ahead, tilt 45 deg down (Algorithm 1, line 6)."""
    region_x: tuple[float, float] = (-0.3, 0.3)
    """Placement region of object centres on the tabletop, world x (m)."""
    region_y: tuple[float, float] = (0.38, 0.82)
    """Placement region, world y (m); the table spans y in [0.25, 0.95]."""

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if not 8 <= self.image_size <= 400:
            raise ValueError(
                f"image_size must be in [8, 400] px, got {self.image_size}"
            )
        if not self.max_step_rad > 0:
            raise ValueError(f"max_step_rad must be > 0, got {self.max_step_rad}")


class StereoHeadSim:
    """MuJoCo stereo head looking at a table with one object of a set.

    Args:
        object_set: ``"train"``, ``"test"``, ``"all"`` or a path to a JSON set file.
        config: task parameters.
        empty_table: show no object (autoencoder pretraining data, SII-C1a); the
            scene's distractors still stand (they are part of the empty table).
        scene: the scene (None: the paper's); see ``fixrl.envs.scene_variation``.
        scene_changes: ``SceneChange``s applied by ``count_step`` when their env
            step comes; the model is built to show every scene they lead to.
        object_scales: beyond the paper, each object of the set at each of these
            scales (``fixrl.envs.objects.at_scales``); (1.0,): the set as it is.
    """

    def __init__(
        self,
        object_set: str | Path = "train",
        config: HeadConfig | None = None,
        empty_table: bool = False,
        scene: SceneConfig | None = None,
        scene_changes: Iterable[SceneChange] = (),
        object_scales: tuple[float, ...] = (1.0,),
    ):
        self.config = config or HeadConfig()
        self.empty_table = empty_table
        self.objects: tuple[ObjectSpec, ...] = at_scales(
            load_object_set(object_set), tuple(object_scales)
        )
        self.schedule = SceneSchedule(scene, scene_changes)
        scenes = self.schedule.scenes
        self.distractors: tuple[ObjectSpec, ...] = (
            load_distractors() if any(s.distractors for s in scenes) else ()
        )
        self.model = build_model(
            self.objects, self.distractors, table_assets(s.table for s in scenes)
        )
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qpos_adr = np.array(
            [
                m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
                for n in JOINT_NAMES
            ]
        )
        joint_ids = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES
        ]
        self.joint_low = m.jnt_range[joint_ids, 0].copy()
        self.joint_high = m.jnt_range[joint_ids, 1].copy()
        self._cam_ids = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, c) for c in CAMERAS
        ]
        self._fovy = [float(m.cam_fovy[i]) for i in self._cam_ids]
        self._table_top_z = self._geom_top("table_top")
        self._object_mocap = [
            m.body_mocapid[
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"object_{o.name}")
            ]
            for o in self.objects
        ]
        self._object_geom = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"object_{o.name}_geom")
            for o in self.objects
        ]
        self.object_index: int | None = None
        self._renderer: MultiCameraRenderer | None = None
        self._editor = SceneEditor(self.model, self.distractors, self._table_top_z)
        self._editor.apply(self.data, self.scene_now)
        self.noise_rng = noise_generator(0)
        """The sensor noise's generator; the envs reseed it from their seed."""
        initial = np.asarray(self.config.initial_joints, dtype=float)
        if np.any(initial < self.joint_low) or np.any(initial > self.joint_high):
            raise ValueError(
                f"initial_joints {initial} outside the joint limits "
                f"[{self.joint_low}, {self.joint_high}]"
            )
        self.set_joints(initial)

    # -- state --------------------------------------------------------------------
    def _geom_top(self, name: str) -> float:
        gid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)
        mujoco.mj_forward(self.model, self.data)
        return float(self.data.geom_xpos[gid][2] + self.model.geom_size[gid][2])

    @property
    def joints(self) -> np.ndarray:
        """q = (left pan, right pan, tilt) in radians."""
        return self.data.qpos[self._qpos_adr].copy()

    def set_joints(self, q: np.ndarray) -> np.ndarray:
        """Set q, clamped at the joint limits; returns the applied configuration."""
        q = np.asarray(q, dtype=float)
        if q.shape != (3,) or not np.all(np.isfinite(q)):
            raise ValueError(
                f"joints must be 3 finite numbers (left pan, right pan, tilt), got {q}"
            )
        q = np.clip(q, self.joint_low, self.joint_high)
        self.data.qpos[self._qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return q

    def apply_action(self, delta_q: np.ndarray) -> np.ndarray:
        """q <- clamp(q + clip(Delta q)) (the action of SII-B1)."""
        delta_q = np.asarray(delta_q, dtype=float)
        if delta_q.shape != (3,) or not np.all(np.isfinite(delta_q)):
            raise ValueError(
                f"the action Delta q must be 3 finite numbers, got {delta_q}"
            )
        bound = self.config.max_step_rad
        return self.set_joints(self.joints + np.clip(delta_q, -bound, bound))

    def park_objects(self) -> None:
        """Take every object off the table (hidden, out of view): the empty table
        until the next ``place_object``."""
        m, d = self.model, self.data
        for mocap, geom in zip(self._object_mocap, self._object_geom, strict=True):
            d.mocap_pos[mocap] = PARKED_POSITION
            m.geom_group[geom] = OBJECT_GROUP
        self.object_index = None
        mujoco.mj_kinematics(m, d)

    def place_object(self, rng: np.random.Generator, index: int | None = None) -> None:
        """Park all objects, then put one (random unless ``index``) at a uniformly
        random position and yaw in the placement region, resting on the tabletop."""
        m, d = self.model, self.data
        self.park_objects()
        if self.empty_table:
            return
        index = int(rng.integers(len(self.objects))) if index is None else index
        obj = self.objects[index]
        x = rng.uniform(*self.config.region_x)
        y = rng.uniform(*self.config.region_y)
        yaw = rng.uniform(0, 2 * np.pi)
        mocap = self._object_mocap[index]
        d.mocap_pos[mocap] = (x, y, self._table_top_z + obj.half_height)
        d.mocap_quat[mocap] = (np.cos(yaw / 2), 0, 0, np.sin(yaw / 2))
        m.geom_group[self._object_geom[index]] = VISIBLE_GROUP
        self.object_index = index
        mujoco.mj_kinematics(m, d)

    # -- scene --------------------------------------------------------------------
    @property
    def scene(self) -> SceneConfig:
        """The scene at construction: what the empty-table images (and hash) show."""
        return self.schedule.scenes[0]

    @property
    def scene_now(self) -> SceneConfig:
        """The scene shown now (``scene`` after the changes applied so far)."""
        return self.schedule.current

    @property
    def scene_version(self) -> int:
        """The number of scheduled changes applied so far."""
        return self.schedule.version

    def count_step(self) -> int:
        """Count one env step and apply the change that falls due (in place);
        returns the scene version."""
        if self.schedule.advance():
            self._editor.apply(self.data, self.scene_now)
        return self.scene_version

    def seed_noise(self, seed: int | None) -> None:
        """Restart the sensor noise's generator from an env seed."""
        self.noise_rng = noise_generator(seed)

    def scene_state(self) -> dict:
        """The checkpointable scene state: env steps counted, scene version and the
        sensor noise's generator state."""
        return {
            **self.schedule.state(),
            "noise_rng": copy.deepcopy(self.noise_rng.bit_generator.state),
        }

    def set_scene_state(self, state: dict) -> None:
        """Restore a ``scene_state()`` (and show that version's scene)."""
        self.schedule.set_state(state)
        self._editor.apply(self.data, self.scene_now)
        self.noise_rng.bit_generator.state = copy.deepcopy(state["noise_rng"])

    # -- sensing ------------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) uint8 RGB images, with the scene's sensor noise if any; the
        GL context is created on first use."""
        if self._renderer is None:
            self._renderer = MultiCameraRenderer(
                self.model, CAMERAS, self.config.image_size
            )
        left, right = self._renderer.render(self.data)
        std = self.scene_now.noise_std
        if std > 0:
            left, right = (
                add_sensor_noise(i, std, self.noise_rng) for i in (left, right)
            )
        return left, right

    @property
    def object_position(self) -> np.ndarray | None:
        """World position of the object's centre of gravity, None on the empty table."""
        if self.object_index is None:
            return None
        return self.data.mocap_pos[self._object_mocap[self.object_index]].copy()

    def optical_centres(self) -> tuple[np.ndarray, np.ndarray]:
        return tuple(self.data.cam_xpos[i].copy() for i in self._cam_ids)

    def project(self, point: np.ndarray) -> list[tuple[np.ndarray, bool]]:
        """Exact projection of a world point in both cameras: [(uv, in_view)] * 2."""
        size = self.config.image_size
        return [
            geometry.project_point(
                point, self.data.cam_xpos[i], self.data.cam_xmat[i], fovy, size, size
            )
            for i, fovy in zip(self._cam_ids, self._fovy, strict=True)
        ]

    def projections_px(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(uv_left, uv_right, in_view[2]) of the object's centre of gravity in the full
        200 x 200 frame (NaN on the empty table or behind a camera)."""
        pos = self.object_position
        if pos is None:
            nan = np.full(2, np.nan)
            return nan, nan.copy(), np.zeros(2, dtype=bool)
        (uv_l, in_l), (uv_r, in_r) = self.project(pos)
        scale = FULL_IMAGE_SIZE / self.config.image_size
        return uv_l * scale, uv_r * scale, np.array([in_l, in_r])

    def fixation_error_px(self) -> float:
        """e_p (eq. 11): mean over cameras of ||P_pr^c - P_I^c||, 200 x 200 frame."""
        uv_l, uv_r, _ = self.projections_px()
        return fixation_error(uv_l, uv_r)

    def oracle_joints(self) -> np.ndarray:
        """The configuration fixating the object exactly (clamped at the limits)."""
        if self.object_position is None:
            raise RuntimeError("no object on the table (empty_table=True)")
        q = geometry.fixating_joints(self.object_position, *self.optical_centres())
        return np.clip(q, self.joint_low, self.joint_high)

    def scene_hash(self) -> str:
        """Hash of what the empty-table images depend on (scene file, image size and
        the scene at construction, which the default leaves out: the paper scene's
        hash is what it always was). Scheduled changes are not in it: autoencoders
        learn the scene a run starts in."""
        extra = () if self.scene.is_default() else (self.scene.cache_key(),)
        return scene_hash(
            self.config.image_size,
            self.config.region_x,
            self.config.region_y,
            tuple(self.joint_low),
            tuple(self.joint_high),
            *extra,
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        raise TypeError(
            "StereoHeadSim holds a GL context and cannot be pickled; "
            "build it inside each process"
        )
