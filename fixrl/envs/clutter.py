"""Static clutter (beyond the paper): the distractor set and where it stands.

The paper's table holds one object (SIII-A; SIV names clutter as a limitation). Here
``SceneConfig.distractors`` = K objects of ``assets/objects/distractors.json`` (shapes,
colours and names no target has) stand for the whole run at K of the fixed places
``CLUTTER_PLACES``, drawn with ``clutter_seed``. The places ring the target placement
region on the tabletop: four in front of it (y = 0.315 m), six behind it
(y = 0.885 m) and one on each side (x = +-0.375 m, y = 0.735 m). Each is outside the
region, 0.15 m from its neighbours (no two distractors overlap: footprints are at
most ``MAX_FOOTPRINT_M``) and seen by both cameras at s_0 (``tests/test_scene.py``
checks these). A target placed at the very edge of the region may touch one.
"""

from __future__ import annotations

import functools

import numpy as np

from fixrl.assets import asset_path
from fixrl.envs.objects import ObjectSpec, load_object_file

DISTRACTOR_FILE = "objects/distractors.json"
# (x, y) of the places on the tabletop, metres, world frame
CLUTTER_PLACES: tuple[tuple[float, float], ...] = (
    *((x, 0.315) for x in (-0.225, -0.075, 0.075, 0.225)),
    *((x, 0.885) for x in (-0.375, -0.225, -0.075, 0.075, 0.225, 0.375)),
    (-0.375, 0.735),
    (0.375, 0.735),
)
MAX_FOOTPRINT_M = 0.05  # a distractor's footprint radius must fit its place


@functools.cache
def load_distractors() -> tuple[ObjectSpec, ...]:
    """The distractor set (validated like any object set, and each fits a place)."""
    path = asset_path(DISTRACTOR_FILE)
    objects = load_object_file(path)
    for obj in objects:
        if obj.footprint_radius > MAX_FOOTPRINT_M:
            raise ValueError(
                f"{path}: distractor {obj.name!r} has a footprint radius of "
                f"{obj.footprint_radius:.3f} m, more than the {MAX_FOOTPRINT_M} m a "
                "place of clutter holds; make it smaller"
            )
    return objects


def distractor_set_text() -> str:
    """The distractor file's text: part of the scene hash when distractors show."""
    return asset_path(DISTRACTOR_FILE).read_text()


def max_distractors() -> int:
    """How many distractors fit: one per object of the set and per place."""
    return min(len(load_distractors()), len(CLUTTER_PLACES))


def check_distractor_count(count: int) -> None:
    if count > max_distractors():
        raise ValueError(
            f"distractors must be at most {max_distractors()} "
            f"({len(load_distractors())} objects in assets/{DISTRACTOR_FILE}, "
            f"{len(CLUTTER_PLACES)} places around the target region), got {count}; "
            f"ask for {max_distractors()} or fewer"
        )


def clutter_layout(count: int, seed: int) -> list[tuple[int, float, float, float]]:
    """(object index, x, y, yaw) of each of ``count`` distractors, from ``seed``.

    Whole permutations are drawn whatever the count, so that one more distractor
    with the same seed keeps the others where they were.
    """
    check_distractor_count(count)
    rng = np.random.default_rng(seed)
    objects = rng.permutation(len(load_distractors()))
    places = rng.permutation(len(CLUTTER_PLACES))
    yaws = rng.uniform(0, 2 * np.pi, len(CLUTTER_PLACES))
    return [
        (int(objects[i]), *CLUTTER_PLACES[places[i]], float(yaws[i]))
        for i in range(count)
    ]
