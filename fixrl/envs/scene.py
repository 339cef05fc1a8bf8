"""Build the MuJoCo model: the static scene (``assets/stereo_head.xml``) + objects.

Each object is a mocap body whose geoms are in ``OBJECT_GROUP``; the simulator shows
the episode's object by moving it into ``VISIBLE_GROUP`` and hides the others, so one
compiled model serves a whole object set. Cones and tori are generated meshes; the
convex shapes of the distractor set (pyramids, prisms, wedges) are meshes given by
their vertices only, which MuJoCo closes into their convex hull.

Scene variation (``fixrl.envs.scene_variation``) adds distractor bodies (prefix
``distractor_``, parked like the objects) and the materials of other table looks; with
none asked for, the model text is exactly the paper scene's.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import mujoco
import numpy as np

from fixrl.assets import asset_path
from fixrl.envs.objects import ObjectSpec, frustum_centroid

SCENE_FILE = "stereo_head.xml"
VISIBLE_GROUP = 0
HEAD_GROUP = 2  # the head's own geoms: never drawn by the cameras
OBJECT_GROUP = 4  # parked objects: hidden
PARKED_POSITION = (0.0, -3.0, -2.0)  # below the floor, behind the head
MESH_SEGMENTS = 32
DISTRACTOR_PREFIX = "distractor"  # body names of the static clutter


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


def _prism_vertices(radius: float, half_height: float, sides: int) -> np.ndarray:
    """Corners of an upright regular prism (one corner towards +x), centred."""
    angles = np.linspace(0, 2 * math.pi, sides, endpoint=False)
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    return np.vstack(
        [np.c_[ring, np.full(sides, z)] for z in (-half_height, half_height)]
    )


def _pyramid_vertices(half_base: float, height: float) -> np.ndarray:
    """Square pyramid whose centroid (h/4 above the base) is the origin."""
    h = half_base
    base = [(x, y, -height / 4) for x in (-h, h) for y in (-h, h)]
    return np.array([*base, (0.0, 0.0, 0.75 * height)])


def _wedge_vertices(half_x: float, half_y: float, half_z: float) -> np.ndarray:
    """A ramp rising towards +y to a height of 2 * half_z, with the origin at the
    height of its centroid (a right triangle's: a third up, 2 * half_z / 3)."""
    low, high = -2 * half_z / 3, 4 * half_z / 3
    corners = [(-half_y, low), (half_y, low), (half_y, high)]
    return np.array([(x, y, z) for x in (-half_x, half_x) for y, z in corners])


def _octahedron_vertices(half_width: float, half_height: float) -> np.ndarray:
    """An octahedron standing on a corner, centred."""
    w, h = half_width, half_height
    return np.array(
        [(w, 0, 0), (-w, 0, 0), (0, w, 0), (0, -w, 0), (0, 0, h), (0, 0, -h)]
    )


def _frustum_vertices(bottom: float, top: float, height: float) -> np.ndarray:
    """A truncated cone (32-gon rings) whose centroid is the origin."""
    low = -frustum_centroid(bottom, top, height)
    angles = np.linspace(0, 2 * math.pi, 32, endpoint=False)
    rings = [
        np.c_[r * np.cos(angles), r * np.sin(angles), np.full(32, z)]
        for r, z in ((bottom, low), (top, low + height))
    ]
    return np.vstack(rings)


# shape -> corners of a convex mesh (MuJoCo makes the hull: no faces needed)
CONVEX_MESHES = {
    "octahedron": _octahedron_vertices,
    "frustum": _frustum_vertices,
    "square_pyramid": _pyramid_vertices,
    "tri_prism": lambda r, hh: _prism_vertices(r, hh, 3),
    "hex_prism": lambda r, hh: _prism_vertices(r, hh, 6),
    "wedge": _wedge_vertices,
}


def _fmt(values: np.ndarray | Sequence[float]) -> str:
    return " ".join(f"{v:.6g}" for v in np.asarray(values).ravel())


def _add_object(
    worldbody: ET.Element, asset: ET.Element, obj: ObjectSpec, prefix: str = "object"
) -> None:
    body = ET.SubElement(
        worldbody,
        "body",
        name=f"{prefix}_{obj.name}",
        mocap="true",
        pos=_fmt(PARKED_POSITION),
    )
    geom = {
        "name": f"{prefix}_{obj.name}_geom",
        "rgba": _fmt([*obj.color, 1.0]),
        "group": str(OBJECT_GROUP),
        "contype": "0",
        "conaffinity": "0",
    }
    if obj.shape in ("cone", "torus"):
        make = _cone_mesh if obj.shape == "cone" else _torus_mesh
        vertices, faces = make(*obj.size)
        mesh_name = f"{prefix}_{obj.name}_mesh"
        ET.SubElement(
            asset, "mesh", name=mesh_name, vertex=_fmt(vertices), face=_fmt(faces)
        )
        geom.update(type="mesh", mesh=mesh_name)
    elif obj.shape in CONVEX_MESHES:
        mesh_name = f"{prefix}_{obj.name}_mesh"
        vertices = CONVEX_MESHES[obj.shape](*obj.size)
        ET.SubElement(asset, "mesh", name=mesh_name, vertex=_fmt(vertices))
        geom.update(type="mesh", mesh=mesh_name)
    else:
        geom.update(type=obj.shape, size=_fmt(obj.size))
    ET.SubElement(body, "geom", geom)


def build_model_xml(
    objects: Sequence[ObjectSpec],
    distractors: Sequence[ObjectSpec] = (),
    assets: Sequence[tuple[str, dict[str, str]]] = (),
) -> str:
    """MJCF text of the scene with every object of the set parked out of sight, plus
    parked ``distractors`` and extra ``assets`` given as (tag, attributes) pairs."""
    root = ET.fromstring(scene_xml())
    worldbody, asset = root.find("worldbody"), root.find("asset")
    for tag, attributes in assets:
        ET.SubElement(asset, tag, attributes)
    for obj in objects:
        _add_object(worldbody, asset, obj)
    for obj in distractors:
        _add_object(worldbody, asset, obj, prefix=DISTRACTOR_PREFIX)
    return ET.tostring(root, encoding="unicode")


def build_model(
    objects: Sequence[ObjectSpec],
    distractors: Sequence[ObjectSpec] = (),
    assets: Sequence[tuple[str, dict[str, str]]] = (),
) -> mujoco.MjModel:
    """Compiled MuJoCo model of the scene, the object set and the scene's extras."""
    return mujoco.MjModel.from_xml_string(build_model_xml(objects, distractors, assets))
