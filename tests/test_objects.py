"""Object sets as data (Fig. 7): built-in sets, custom files, malformed files."""

from __future__ import annotations

import copy
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from fixrl import keys
from fixrl.assets import asset_path
from fixrl.config.learner import parse_learner_args
from fixrl.envs import StereoFixationEnv, load_object_set
from fixrl.envs.objects import at_scales
from fixrl.envs.scene import CONVEX_MESHES


def _table_rgb() -> tuple[float, ...]:
    """The table's colour, from the scene's ``table_material``."""
    root = ET.parse(asset_path("stereo_head.xml")).getroot()
    material = root.find(".//material[@name='table_material']")
    return tuple(float(v) for v in material.get("rgba").split()[:3])


def is_turquoise(color) -> bool:
    """The paper's new test colour: blue-green, little red (r < 0.3, g and b > 0.6)."""
    r, g, b = color
    return r < 0.3 and g > 0.6 and b > 0.6


def test_builtin_sets_load():
    """The training set has >= 8 objects, the test set >= 4, "all" is both."""
    train, test = load_object_set("train"), load_object_set("test")
    assert len(train) >= 8 and len(test) >= 4
    assert load_object_set("all") == train + test
    assert {o.shape for o in train} == {"cylinder", "box", "sphere"}


def test_test_shapes_are_new():
    """No test object has a shape of the training set (SIII-A)."""
    train_shapes = {o.shape for o in load_object_set("train")}
    assert all(o.shape not in train_shapes for o in load_object_set("test"))


def test_turquoise_only_in_test():
    """Turquoise appears in the test set and nowhere in the training set."""
    assert not any(is_turquoise(o.color) for o in load_object_set("train"))
    assert any(is_turquoise(o.color) for o in load_object_set("test"))


def test_the_evaluation_set_is_new_in_shape_size_and_colour():
    """The evaluation-only set: shapes outside the training and test sets, or
    training shapes larger or smaller than every training object of that shape;
    colours >= 0.3 from every other object's and the table's; its new meshes stand
    on the table (their lowest corner at z = 0)."""
    train, test = load_object_set("train"), load_object_set("test")
    others = train + test + load_object_set(asset_path("objects/distractors.json"))
    evaluation = load_object_set("eval")
    known_shapes = {o.shape for o in train + test}
    for obj in evaluation:
        new_shape = obj.shape not in known_shapes
        # a training shape: larger or smaller than every training object of it
        same = [max(o.size) for o in train if o.shape == obj.shape]
        new_size = bool(same) and (
            max(obj.size) >= 1.3 * max(same) or max(obj.size) <= 0.7 * min(same)
        )
        assert new_shape or new_size, obj.name
        assert min(math.dist(obj.color, o.color) for o in others) >= 0.3, obj.name
        assert math.dist(obj.color, _table_rgb()) >= 0.3, obj.name
        assert obj.name not in {o.name for o in others}
    for obj in evaluation:
        if obj.shape in CONVEX_MESHES:
            lowest = CONVEX_MESHES[obj.shape](*obj.size)[:, 2].min()
            assert lowest == pytest.approx(-obj.half_height), obj.name


CUSTOM = {
    "objects": [
        {
            "name": "tall_box",
            "shape": "box",
            "size": [0.02, 0.02, 0.07],
            "color": [0.9, 0.9, 0.1],
        },
        {
            "name": "flat_torus",
            "shape": "torus",
            "size": [0.05, 0.01],
            "color": [0.1, 0.8, 0.8],
        },
    ]
}


def test_custom_set_end_to_end(tmp_path):
    """A user's JSON file works as object_set: its objects are placed and seen."""
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(CUSTOM))
    env = StereoFixationEnv(path, seed=0, image_size=32)
    names = set()
    for _ in range(6):
        td = env.reset()
        names.add(env.sim.objects[env.sim.object_index].name)
        assert td[keys.IN_VIEW_LEFT].item() and td[keys.IN_VIEW_RIGHT].item()
    data = env.rollout(3)
    env.close()
    assert names <= {"tall_box", "flat_torus"} and len(names) >= 1
    assert [o.name for o in load_object_set(path)] == ["tall_box", "flat_torus"]
    assert data["next", keys.PIXELS_LEFT].float().std() > 5.0


_DELETE = object()  # marks a field to remove


def _with(index: int, field: str, value) -> dict:
    data = copy.deepcopy(CUSTOM)
    if value is _DELETE:
        del data["objects"][index][field]
    else:
        data["objects"][index][field] = value
    return data


@pytest.mark.parametrize(
    ("index", "field", "value", "why"),
    [
        (1, "color", _DELETE, "missing"),
        (0, "shape", "pyramid", "must be one of"),
        (1, "size", [0.05], "needs 2 numbers"),
        (0, "size", [0.02, -0.02, 0.07], "in (0, 0.15]"),
        (0, "size", [0.02, 0.02, 0.5], "in (0, 0.15]"),
        (1, "color", [0.1, 0.8, 1.5], "3 numbers in [0, 1]"),
        (1, "color", "turquoise", "3 numbers in [0, 1]"),
        (0, "name", "tall box", "identifier"),
    ],
)
def test_malformed_entry_names_file_entry_and_field(tmp_path, index, field, value, why):
    """A bad field fails with a message naming the file, the entry and the field."""
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_with(index, field, value)))
    with pytest.raises(ValueError) as err:
        load_object_set(path)
    message = str(err.value)
    assert str(path) in message and f"object #{index}" in message
    assert f"field {field!r}" in message and why in message
    name = CUSTOM["objects"][index]["name"] if field != "name" else value
    assert repr(name) in message


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("{not json", "not valid JSON"),
        (json.dumps({"things": []}), "under the key 'objects'"),
        (json.dumps({"objects": []}), "non-empty list"),
        (json.dumps({"objects": [CUSTOM["objects"][0]] * 2}), "names must be unique"),
        (json.dumps({"objects": [[1, 2]]}), "must be a JSON object"),
    ],
)
def test_malformed_file_names_file(tmp_path, text, why):
    """File-level problems (syntax, layout, duplicates) name the file."""
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ValueError, match="bad.json") as err:
        load_object_set(path)
    assert why in str(err.value)


def test_unknown_set_and_missing_file(tmp_path):
    """A wrong set name or a missing file says what is expected."""
    with pytest.raises(ValueError, match="train"):
        load_object_set("training")
    with pytest.raises(FileNotFoundError, match="nope.json"):
        load_object_set(tmp_path / "nope.json")
    with pytest.raises(ValueError, match="object #0"):
        StereoFixationEnv(_write(tmp_path, _with(0, "shape", "cube")), image_size=32)


def _write(tmp_path, data: dict):
    path = tmp_path / "env.json"
    path.write_text(json.dumps(data))
    return path


def test_objects_at_scales_keep_shape_and_colour_and_change_the_view():
    """``at_scales``: every object at every scale, sizes times the factor, the same
    shape and colour; scale 1 is the set itself (the paper's objects, same names).
    Rendered at the same placement, a sphere at half its radius covers about a
    quarter of the pixels it covers at full size."""
    train = load_object_set("train")
    assert at_scales(train, (1.0,)) == train
    both = at_scales(train, (0.5, 1.0))
    assert len(both) == 2 * len(train)
    half, full = both[0], both[1]
    assert full == train[0] and half.name == f"{train[0].name}_x50"
    assert (half.shape, half.color) == (full.shape, full.color)
    assert half.size == tuple(v / 2 for v in full.size)
    assert math.isclose(half.half_height, full.half_height / 2)

    path = asset_path("objects/train.json")
    env = StereoFixationEnv(path, image_size=64, object_scales=(0.5, 1.0))
    sphere = [o.name for o in load_object_set(path)].index("white_sphere")
    covered = []
    for index in (2 * sphere, 2 * sphere + 1):
        env.sim.place_object(np.random.default_rng(3), index)
        env.sim.set_joints(env.sim.oracle_joints())  # fixating it
        left, _ = env.sim.render()
        env.sim.park_objects()
        empty, _ = env.sim.render()
        covered.append(int((np.abs(left.astype(int) - empty).sum(-1) > 30).sum()))
    env.close()
    assert covered[1] > 20 and 0.1 < covered[0] / covered[1] < 0.45


def test_an_object_scale_that_does_not_fit_is_refused(capsys):
    """A scale that makes an object larger than the tabletop region allows, or one
    that is not positive, fails with the object, the limit and the flag."""
    with pytest.raises(
        ValueError, match=r"yellow_cylinder at scale 2 .*--object-scales"
    ):
        at_scales(load_object_set("train"), (1.0, 2.0))
    with pytest.raises(ValueError, match="> 0"):
        at_scales(load_object_set("train"), (-1.0,))
    with pytest.raises(ValueError, match="differ by at least 0.01"):
        at_scales(load_object_set("train"), (1.0, 0.5, 1.0))
    with pytest.raises(ValueError, match="object_scales"):
        parse_learner_args(["--object-scales", "2"])
    with pytest.raises(SystemExit):
        parse_learner_args(["--object-scales", "0"])
    assert "--object-scales" in capsys.readouterr().err
