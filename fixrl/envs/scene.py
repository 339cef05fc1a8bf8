"""Build the MuJoCo model: the static scene (``assets/stereo_head.xml``) + objects.

Each object is a mocap body whose geoms are in ``OBJECT_GROUP``; the simulator shows
the episode's object by moving it into ``VISIBLE_GROUP`` and hides the others, so one
compiled model serves a whole object set. Cones and tori are generated meshes.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import mujoco
import numpy as np

from fixrl.assets import asset_path
from fixrl.envs.objects import ObjectSpec

SCENE_FILE = "stereo_head.xml"
VISIBLE_GROUP = 0
HEAD_GROUP = 2  # the head's own geoms: never drawn by the cameras
OBJECT_GROUP = 4  # parked objects: hidden
PARKED_POSITION = (0.0, -3.0, -2.0)  # below the floor, behind the head
MESH_SEGMENTS = 32


def scene_xml() -> str:
    """The static scene (no objects) as MJCF text."""
    return asset_path(SCENE_FILE).read_text()


def scene_hash(*extra: object) -> str:
    """Hash of the static scene plus settings; keys caches of empty-table renders."""
    digest = hashlib.sha256(scene_xml().encode())
    for item in extra:
        digest.update(repr(item).encode())
    return digest.hexdigest()[:16]


def _cone_mesh(radius: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices/faces of a cone whose centroid (h/4 above the base) is the origin."""
    angles = np.linspace(0, 2 * math.pi, MESH_SEGMENTS, endpoint=False)
    base = np.stack(
        [
            radius * np.cos(angles),
            radius * np.sin(angles),
            np.full_like(angles, -height / 4),
        ],
        axis=1,
    )
    apex, centre = [0, 0, 0.75 * height], [0, 0, -height / 4]
    vertices = np.vstack([base, apex, centre])
    n = MESH_SEGMENTS
    faces = [(i, (i + 1) % n, n) for i in range(n)] + [
        ((i + 1) % n, i, n + 1) for i in range(n)
    ]
    return vertices, np.array(faces)


def _torus_mesh(major: float, tube: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices/faces of a torus lying flat, centred at the origin."""
    n, m = MESH_SEGMENTS, MESH_SEGMENTS // 2
    u, v = np.meshgrid(
        np.linspace(0, 2 * math.pi, n, endpoint=False),
        np.linspace(0, 2 * math.pi, m, endpoint=False),
        indexing="ij",
    )
    ring = major + tube * np.cos(v)
    vertices = np.stack(
        [ring * np.cos(u), ring * np.sin(u), tube * np.sin(v)], -1
    ).reshape(-1, 3)
    faces = []
    for i in range(n):
        for j in range(m):
            a, b = i * m + j, ((i + 1) % n) * m + j
            c, d = ((i + 1) % n) * m + (j + 1) % m, i * m + (j + 1) % m
            faces += [(a, b, c), (a, c, d)]
    return vertices, np.array(faces)


def _fmt(values: np.ndarray | Sequence[float]) -> str:
    return " ".join(f"{v:.6g}" for v in np.asarray(values).ravel())


def _add_object(worldbody: ET.Element, asset: ET.Element, obj: ObjectSpec) -> None:
    body = ET.SubElement(
        worldbody,
        "body",
        name=f"object_{obj.name}",
        mocap="true",
        pos=_fmt(PARKED_POSITION),
    )
    geom = {
        "name": f"object_{obj.name}_geom",
        "rgba": _fmt([*obj.color, 1.0]),
        "group": str(OBJECT_GROUP),
        "contype": "0",
        "conaffinity": "0",
    }
    if obj.shape in ("cone", "torus"):
        make = _cone_mesh if obj.shape == "cone" else _torus_mesh
        vertices, faces = make(*obj.size)
        mesh_name = f"object_{obj.name}_mesh"
        ET.SubElement(
            asset, "mesh", name=mesh_name, vertex=_fmt(vertices), face=_fmt(faces)
        )
        geom.update(type="mesh", mesh=mesh_name)
    else:
        geom.update(type=obj.shape, size=_fmt(obj.size))
    ET.SubElement(body, "geom", geom)


def build_model_xml(objects: Sequence[ObjectSpec]) -> str:
    """MJCF text of the scene with every object of the set parked out of sight."""
    root = ET.fromstring(scene_xml())
    worldbody, asset = root.find("worldbody"), root.find("asset")
    for obj in objects:
        _add_object(worldbody, asset, obj)
    return ET.tostring(root, encoding="unicode")


def build_model(objects: Sequence[ObjectSpec]) -> mujoco.MjModel:
    """Compiled MuJoCo model of the scene and the object set."""
    return mujoco.MjModel.from_xml_string(build_model_xml(objects))
