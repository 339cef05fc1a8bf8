"""``SceneEditor``: a ``SceneConfig`` shown on a compiled model, edited in place.

Lights, the tabletop's material and the distractors' mocap bodies are what a scene
changes; editing them in the compiled model (never recompiling) keeps the GL context
and its uploaded textures, so a scheduled change costs no more than a step. The
model must hold what the scenes need (``table_assets``, the distractor bodies), which
``StereoHeadSim`` builds from the whole schedule.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import mujoco
import numpy as np

from fixrl.envs.clutter import clutter_layout
from fixrl.envs.objects import ObjectSpec
from fixrl.envs.scene import (
    DISTRACTOR_PREFIX,
    OBJECT_GROUP,
    PARKED_POSITION,
    VISIBLE_GROUP,
)
from fixrl.envs.scene_variation import (
    DEFAULT_TABLE,
    TABLE_LOOKS,
    Colour,
    SceneConfig,
    light_colour,
)

# an explicit RGB table: one untextured material whose rgba is edited in place
COLOUR_MATERIAL = ("material", {"name": "table_colour_material", "rgba": "1 1 1 1"})
CEILING_LIGHT = "ceiling_light"  # the scene file's directional light, straight down


def table_material(table: str | Colour) -> str:
    """Name of the tabletop's material for a look."""
    if not isinstance(table, str):
        return COLOUR_MATERIAL[1]["name"]
    return "table_material" if table == DEFAULT_TABLE else f"table_{table}_material"


def table_assets(tables: Iterable[str | Colour]) -> list[tuple[str, dict[str, str]]]:
    """The MJCF assets the looks ``tables`` need beyond the scene file's."""
    assets, seen = [], set()
    for table in tables:
        key = table if isinstance(table, str) else "colour"
        if key in seen or key == DEFAULT_TABLE:
            continue
        seen.add(key)
        assets += TABLE_LOOKS[table] if isinstance(table, str) else [COLOUR_MATERIAL]
    return assets


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    return mujoco.mj_name2id(model, kind, name)


class SceneEditor:
    """Shows a ``SceneConfig`` on a compiled model, in place: light colours and
    direction (``light_diffuse``/``light_ambient``/``light_specular``/``light_dir``
    and the headlight), the tabletop's material (``geom_matid``, ``mat_rgba``) and the
    distractors' mocap bodies. Every value is computed from the model's values at
    construction, so the default scene writes back exactly what the file gave."""

    def __init__(
        self,
        model: mujoco.MjModel,
        distractors: Sequence[ObjectSpec],
        table_top_z: float,
    ):
        m, obj = model, mujoco.mjtObj
        self._model, self._top_z = m, table_top_z
        self._light = _id(m, obj.mjOBJ_LIGHT, CEILING_LIGHT)
        self._dir = m.light_dir[self._light].copy()
        self._lights = [
            (m.light_diffuse, m.light_diffuse.copy()),
            (m.light_ambient, m.light_ambient.copy()),
            (m.light_specular, m.light_specular.copy()),
        ]
        head = m.vis.headlight
        self._head = {
            k: np.array(getattr(head, k)) for k in ("ambient", "diffuse", "specular")
        }
        self._table = _id(m, obj.mjOBJ_GEOM, "table_top")
        self._distractors = tuple(distractors)
        self._mocap = [
            m.body_mocapid[_id(m, obj.mjOBJ_BODY, f"{DISTRACTOR_PREFIX}_{d.name}")]
            for d in self._distractors
        ]
        self._geoms = [
            _id(m, obj.mjOBJ_GEOM, f"{DISTRACTOR_PREFIX}_{d.name}_geom")
            for d in self._distractors
        ]

    def apply(self, data: mujoco.MjData, scene: SceneConfig) -> None:
        """Make the model and ``data`` show ``scene`` (then kinematics and lights)."""
        self._lighting(scene)
        self._tabletop(scene.table)
        self._clutter(data, scene)
        mujoco.mj_kinematics(self._model, data)
        mujoco.mj_camlight(self._model, data)

    def _lighting(self, scene: SceneConfig) -> None:
        factor = scene.light_intensity * light_colour(scene.light_temperature_k)
        for values, base in self._lights:
            values[:] = base * factor
        head = self._model.vis.headlight
        for name, base in self._head.items():
            getattr(head, name)[:] = base * factor
        if scene.light_elevation_deg == 0:
            self._model.light_dir[self._light] = self._dir  # the file's, exactly
        else:
            e = math.radians(scene.light_elevation_deg)
            a = math.radians(scene.light_azimuth_deg)
            self._model.light_dir[self._light] = (
                math.sin(e) * math.cos(a),
                math.sin(e) * math.sin(a),
                -math.cos(e),
            )

    def _tabletop(self, table: str | Colour) -> None:
        m, name = self._model, table_material(table)
        material = _id(m, mujoco.mjtObj.mjOBJ_MATERIAL, name)
        if material < 0:
            raise ValueError(
                f"table {table!r} needs the material {name!r}, which this model "
                "lacks: name every table look in scene or scene_changes when the "
                "simulator is built"
            )
        m.geom_matid[self._table] = material
        if not isinstance(table, str):
            m.mat_rgba[material] = (*table, 1.0)

    def _clutter(self, data: mujoco.MjData, scene: SceneConfig) -> None:
        if scene.distractors and not self._distractors:
            raise ValueError(
                f"distractors={scene.distractors} needs the distractor bodies, which "
                "this model lacks: give the count in scene or scene_changes when the "
                "simulator is built"
            )
        m = self._model
        for mocap, geom in zip(self._mocap, self._geoms, strict=True):
            data.mocap_pos[mocap] = PARKED_POSITION
            m.geom_group[geom] = OBJECT_GROUP
        for index, x, y, yaw in clutter_layout(scene.distractors, scene.clutter_seed):
            obj, mocap = self._distractors[index], self._mocap[index]
            data.mocap_pos[mocap] = (x, y, self._top_z + obj.half_height)
            data.mocap_quat[mocap] = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
            m.geom_group[self._geoms[index]] = VISIBLE_GROUP
