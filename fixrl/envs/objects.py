"""Object sets as data (paper Fig. 7): JSON files, one entry per object.

An entry is ``{"name": str, "shape": str, "size": [float, ...], "color": [r, g, b]}``
with colours in [0, 1]. Sizes use MuJoCo's conventions; see ``SHAPE_SIZES``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from fixrl.assets import asset_path

# shape -> names of its size parameters (metres)
SHAPE_SIZES: dict[str, tuple[str, ...]] = {
    "sphere": ("radius",),
    "cylinder": ("radius", "half_height"),
    "box": ("half_x", "half_y", "half_z"),
    "capsule": ("radius", "half_length"),
    "ellipsoid": ("semi_x", "semi_y", "semi_z"),
    "cone": ("base_radius", "height"),
    "torus": ("major_radius", "tube_radius"),
    # convex meshes of the distractor set (no target has them, beyond the paper)
    "square_pyramid": ("half_base", "height"),
    "tri_prism": ("radius", "half_height"),
    "hex_prism": ("radius", "half_height"),
    "wedge": ("half_x", "half_y", "half_z"),
    # convex meshes of the evaluation-only set (no run trains on them)
    "octahedron": ("half_width", "half_height"),
    "frustum": ("bottom_radius", "top_radius", "height"),
}
BUILTIN_SETS = ("train", "test", "eval", "all")
MAX_SIZE_M = 0.15  # larger objects would not fit the tabletop region


@dataclass(frozen=True)
class ObjectSpec:
    """One object: its name, shape, MuJoCo size parameters and RGB colour."""

    name: str
    shape: str
    size: tuple[float, ...]
    color: tuple[float, float, float]

    @property
    def half_height(self) -> float:
        """Height of the centre of gravity above the supporting plane."""
        s = self.size
        return {
            "sphere": lambda: s[0],
            "cylinder": lambda: s[1],
            "box": lambda: s[2],
            "capsule": lambda: s[0] + s[1],
            "ellipsoid": lambda: s[2],
            "cone": lambda: s[1] / 4.0,  # a solid cone's centroid is at h/4
            "torus": lambda: s[1],
            "square_pyramid": lambda: s[1] / 4.0,  # like the cone's centroid
            "tri_prism": lambda: s[1],
            "hex_prism": lambda: s[1],
            "wedge": lambda: 2.0 * s[2] / 3.0,  # a right triangle's centroid
            "octahedron": lambda: s[1],  # standing on a corner
            "frustum": lambda: frustum_centroid(*s),
        }[self.shape]()

    @property
    def footprint_radius(self) -> float:
        """Radius of a disc on the table that contains the object for any yaw."""
        s = self.size
        return {
            "sphere": lambda: s[0],
            "cylinder": lambda: s[0],
            "box": lambda: math.hypot(s[0], s[1]),
            "capsule": lambda: s[0],
            "ellipsoid": lambda: max(s[0], s[1]),
            "cone": lambda: s[0],
            "torus": lambda: s[0] + s[1],
            "square_pyramid": lambda: math.hypot(s[0], s[0]),
            "tri_prism": lambda: s[0],
            "hex_prism": lambda: s[0],
            "wedge": lambda: math.hypot(s[0], s[1]),
            "octahedron": lambda: s[0],
            "frustum": lambda: max(s[0], s[1]),
        }[self.shape]()


def frustum_centroid(bottom: float, top: float, height: float) -> float:
    """Height of a solid frustum's centroid above its base (h/4 for a cone, h/2 for
    a cylinder)."""
    return (
        height
        * (bottom**2 + 2 * bottom * top + 3 * top**2)
        / (4 * (bottom**2 + bottom * top + top**2))
    )


def _entry_error(
    path: Path, index: int, entry: object, field: str, why: str
) -> ValueError:
    name = entry.get("name", "?") if isinstance(entry, dict) else "?"
    return ValueError(f"{path}: object #{index} ({name!r}): field {field!r}: {why}")


def _parse_entry(path: Path, index: int, entry: object) -> ObjectSpec:
    if not isinstance(entry, dict):
        raise _entry_error(path, index, entry, "<entry>", "must be a JSON object")
    for field in ("name", "shape", "size", "color"):
        if field not in entry:
            raise _entry_error(path, index, entry, field, "missing")
    name, shape, size, color = (entry[k] for k in ("name", "shape", "size", "color"))
    if not isinstance(name, str) or not name.isidentifier():
        raise _entry_error(
            path, index, entry, "name", f"must be an identifier, got {name!r}"
        )
    if shape not in SHAPE_SIZES:
        raise _entry_error(
            path,
            index,
            entry,
            "shape",
            f"must be one of {sorted(SHAPE_SIZES)}, got {shape!r}",
        )
    expected = SHAPE_SIZES[shape]
    if (
        not isinstance(size, list)
        or len(size) != len(expected)
        or not all(isinstance(v, (int, float)) and 0 < v <= MAX_SIZE_M for v in size)
    ):
        raise _entry_error(
            path,
            index,
            entry,
            "size",
            f"a {shape} needs {len(expected)} numbers {list(expected)}"
            f" in (0, {MAX_SIZE_M}] m, got {size!r}",
        )
    if (
        not isinstance(color, list)
        or len(color) != 3
        or not all(isinstance(v, (int, float)) and 0 <= v <= 1 for v in color)
    ):
        raise _entry_error(
            path, index, entry, "color", f"needs 3 numbers in [0, 1], got {color!r}"
        )
    return ObjectSpec(
        name, shape, tuple(float(v) for v in size), tuple(float(v) for v in color)
    )


def load_object_file(path: str | Path) -> tuple[ObjectSpec, ...]:
    """Read and validate one object-set file; errors name the file, entry and field."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"object set file {path} does not exist") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from None
    entries = data.get("objects") if isinstance(data, dict) else None
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{path}: needs a non-empty list under the key 'objects'")
    objects = tuple(_parse_entry(path, i, e) for i, e in enumerate(entries))
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: object names must be unique, got {names}")
    return objects


def scaled(obj: ObjectSpec, factor: float) -> ObjectSpec:
    """``obj`` with every size parameter times ``factor`` (the same shape, colour
    and proportions), named ``<name>_x<percent>``; 1 gives ``obj`` itself."""
    if factor == 1.0:
        return obj
    if not (math.isfinite(factor) and factor > 0):
        raise ValueError(f"an object scale must be a number > 0, got {factor!r}")
    size = tuple(v * factor for v in obj.size)
    if max(size) > MAX_SIZE_M:
        raise ValueError(
            f"{obj.name} at scale {factor:g} has a size parameter of {max(size):.3f}"
            f" m, above the {MAX_SIZE_M} m that fits the tabletop region: use a "
            f"scale of at most {MAX_SIZE_M / max(obj.size):.2f} (--object-scales)"
        )
    return ObjectSpec(f"{obj.name}_x{round(100 * factor)}", obj.shape, size, obj.color)


def at_scales(
    objects: tuple[ObjectSpec, ...], scales: tuple[float, ...]
) -> tuple[ObjectSpec, ...]:
    """Every object at every scale, object by object (scales (1,): ``objects``)."""
    if not scales:
        raise ValueError("object scales must hold at least one factor, e.g. (1.0,)")
    out = tuple(scaled(o, f) for o in objects for f in scales)
    if len({o.name for o in out}) != len(out):  # copies are named by percent
        raise ValueError(
            f"object scales must differ by at least 0.01 (each names its copies "
            f"by percent), got {tuple(scales)} (--object-scales)"
        )
    return out


def load_object_set(object_set: str | Path) -> tuple[ObjectSpec, ...]:
    """``"train"``, ``"test"``, ``"eval"`` (evaluation only: no run trains on it),
    ``"all"`` (train + test) or the path of a JSON file."""
    if isinstance(object_set, str) and object_set in BUILTIN_SETS:
        if object_set == "all":
            return load_object_set("train") + load_object_set("test")
        return load_object_file(asset_path(f"objects/{object_set}.json"))
    path = Path(object_set)
    if not path.suffix == ".json":
        raise ValueError(
            f"object_set must be one of {BUILTIN_SETS} or a path to a .json file, "
            f"got {object_set!r}"
        )
    return load_object_file(path)
