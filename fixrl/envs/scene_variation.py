"""Seeded scene variation (beyond the paper): lights, table, clutter, sensor noise.

The paper's world never changes, and its SIV names the two limits this lifts for
study: the environment cannot vary during learning, and there is no clutter.
``SceneConfig`` describes one scene; its defaults are the paper's, and with them the
model, the frames and ``StereoHeadSim.scene_hash()`` are exactly those of the paper
scene (existing autoencoder caches stay valid). ``SceneChange`` schedules a new scene
at an env step; ``SceneSchedule`` counts the steps and says which scene is due.
``fixrl.envs.scene_editor.SceneEditor`` shows a scene by editing the compiled model
in place: a change during a run never recompiles the model nor rebuilds the GL
context.

Everything is seeded: the distractors' layout by ``clutter_seed``, the sensor noise
by the env's seed (``noise_generator``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np

from fixrl.envs.clutter import (
    CLUTTER_PLACES,
    check_distractor_count,
    distractor_set_text,
)
from fixrl.options import NonNegativeFloat, NonNegativeInt, Range, check_fields

DEFAULT_TABLE = "default"
# named looks of the tabletop: the MJCF assets each adds ("table_<name>_material")
TABLE_LOOKS: dict[str, tuple[tuple[str, dict[str, str]], ...]] = {
    "checker": (
        (
            "texture",
            {
                "name": "table_checker_texture",
                "type": "2d",
                "builtin": "checker",
                "rgb1": "0.85 0.85 0.82",
                "rgb2": "0.3 0.32 0.36",
                "width": "64",
                "height": "64",
            },
        ),
        (
            "material",
            {
                "name": "table_checker_material",
                "texture": "table_checker_texture",
                "texrepeat": "10 10",
                "texuniform": "true",
            },
        ),
    ),
    "dark_wood": (
        ("material", {"name": "table_dark_wood_material", "rgba": "0.36 0.22 0.12 1"}),
    ),
}
TABLE_NAMES = (DEFAULT_TABLE, *TABLE_LOOKS)
WHITE_KELVIN = 6500.0  # the colour temperature whose light is white (1, 1, 1)

Colour = tuple[float, float, float]
FLOAT_FIELDS = (
    "light_intensity",
    "light_azimuth_deg",
    "light_elevation_deg",
    "light_temperature_k",
    "noise_std",
)


def kelvin_to_rgb(kelvin: float) -> np.ndarray:
    """RGB in [0, 1] of a black body at ``kelvin``: Tanner Helland's fit of the CIE
    1964 black-body colours (1000-40000 K), the usual approximation in graphics."""
    t = kelvin / 100.0
    red = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    green = (
        99.4708025861 * math.log(t) - 161.1195681661
        if t <= 66
        else 288.1221695283 * (t - 60) ** -0.0755148492
    )
    if t >= 66:
        blue = 255.0
    elif t <= 19:
        blue = 0.0
    else:
        blue = 138.5177312231 * math.log(t - 10) - 305.0447927307
    return np.clip(np.array([red, green, blue]), 0, 255) / 255.0


def light_colour(kelvin: float | None) -> np.ndarray:
    """Multiplier of the lights' RGB: 1 without a temperature, else the black body's
    colour divided by that of 6500 K, so that 6500 K is (1, 1, 1)."""
    if kelvin is None:
        return np.ones(3)
    return kelvin_to_rgb(kelvin) / kelvin_to_rgb(WHITE_KELVIN)


def _table_value(table: Any) -> Any:
    """``table`` with an RGB given as a list, an array or "r,g,b" made a tuple."""
    items = table.split(",") if isinstance(table, str) and "," in table else table
    if isinstance(items, (list, tuple, np.ndarray)):
        try:
            return tuple(float(v) for v in items)
        except (TypeError, ValueError):
            return table  # refused by the check, which names the accepted forms
    return table


@dataclass(frozen=True)
class SceneConfig:
    """One scene of the world; the defaults are the paper's scene (SIII-A)."""

    light_intensity: NonNegativeFloat = 1.0
    """Scale of every light (ceiling light and headlight): 0 is dark, 1 the paper's."""
    light_azimuth_deg: Annotated[float, Range(-180, 180)] = 0.0
    """Direction the ceiling light leans to when tilted (deg): 0 towards +x (the
    head's right), 90 towards +y (away from the head)."""
    light_elevation_deg: Annotated[float, Range(0, 80)] = 0.0
    """Tilt of the ceiling light from straight down (deg); 0 is the paper's."""
    light_temperature_k: Annotated[float, Range(1500, 15000)] | None = None
    """Colour temperature of the lights (K; black-body colour, 6500 K is white);
    None: the paper's white light."""
    table: str | tuple[float, float, float] = DEFAULT_TABLE
    """Tabletop look: "default" (the paper's), "checker", "dark_wood", or an RGB
    colour in [0, 1], as a tuple or as "r,g,b"."""
    distractors: NonNegativeInt = 0
    """Static clutter: this many objects of assets/objects/distractors.json stand
    around the target region for the whole run (part of the empty table)."""
    clutter_seed: NonNegativeInt = 0
    """Seed of which distractors stand at which places, and their yaw."""
    noise_std: Annotated[float, Range(0, 255)] = 0.0
    """Gaussian camera noise: standard deviation per pixel and channel, 0-255 units,
    drawn from the env's seeded generator; 0: noiseless (the paper's)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "table", _table_value(self.table))
        _check_table(self.table)
        check_fields(self)
        check_distractor_count(self.distractors)
        for name in FLOAT_FIELDS:  # 1 and 1.0 are one scene, with one cache key
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, float(value))

    def is_default(self) -> bool:
        """The paper's scene (its frames and hash are the paper scene's)."""
        return self == SceneConfig()

    def cache_key(self) -> str:
        """Text that changes whenever the empty-table images would: the fields, the
        table look's definition and, with distractors, their file and places."""
        parts = [repr(dataclasses.astuple(self))]
        if isinstance(self.table, str) and self.table != DEFAULT_TABLE:
            parts.append(repr(TABLE_LOOKS[self.table]))
        if self.distractors:
            text = distractor_set_text().encode()
            parts += [hashlib.sha256(text).hexdigest(), repr(CLUTTER_PLACES)]
        return "|".join(parts)


def _check_table(table: Any) -> None:
    if isinstance(table, str):
        ok = table in TABLE_NAMES
    else:
        ok = (
            isinstance(table, tuple)
            and len(table) == 3
            and all(math.isfinite(v) and 0 <= v <= 1 for v in table)
        )
    if not ok:
        raise ValueError(
            f"table must be one of {TABLE_NAMES} or an RGB colour of 3 numbers in "
            f'[0, 1] (a tuple, or "r,g,b"), got {table!r}'
        )


SCENE_FIELDS = tuple(f.name for f in dataclasses.fields(SceneConfig))


def as_scene(scene: Any) -> SceneConfig | None:
    """``scene`` as a ``SceneConfig``: one given, a dict of its fields (a config
    file's), or None (the paper's scene)."""
    if scene is None or isinstance(scene, SceneConfig):
        return scene
    if isinstance(scene, Mapping):
        unknown = sorted(set(scene) - set(SCENE_FIELDS))
        if unknown:
            raise ValueError(
                f"scene names {unknown}, which are not SceneConfig fields; use some "
                f"of {list(SCENE_FIELDS)}"
            )
        return SceneConfig(**scene)
    raise ValueError(
        f"scene must be a SceneConfig, a dict of its fields or None, got {scene!r}"
    )


@dataclass(frozen=True)
class SceneChange:
    """At env step ``at_step`` (counted from the env's construction, across episodes)
    the scene becomes the previous one with ``changes`` (SceneConfig fields)."""

    at_step: int
    """The env step whose observation first shows the change (0: from the start)."""
    changes: Mapping[str, Any]
    """New values of SceneConfig fields, e.g. {"light_intensity": 0.5}."""

    def __post_init__(self) -> None:
        step = self.at_step
        if isinstance(step, bool) or not isinstance(step, int) or step < 0:
            raise ValueError(
                f"SceneChange at_step must be an integer >= 0 (env steps since the "
                f"env was made), got {step!r}"
            )
        if not isinstance(self.changes, Mapping) or not self.changes:
            raise ValueError(
                f"SceneChange(at_step={step}) changes must be a non-empty dict of "
                f"SceneConfig fields, e.g. {{'light_intensity': 0.5}}, got "
                f"{self.changes!r}"
            )
        unknown = sorted(set(self.changes) - set(SCENE_FIELDS))
        if unknown:
            raise ValueError(
                f"SceneChange(at_step={step}) changes {unknown}, which are not "
                f"SceneConfig fields; use some of {list(SCENE_FIELDS)}"
            )
        object.__setattr__(self, "changes", dict(self.changes))  # the caller's copy


def _scene_change(item: Any) -> SceneChange:
    if isinstance(item, SceneChange):
        return item
    if isinstance(item, Mapping) and set(item) == {"at_step", "changes"}:
        return SceneChange(**item)
    if isinstance(item, (tuple, list)) and len(item) == 2:
        return SceneChange(*item)
    raise ValueError(
        f"each scene change must be a SceneChange(at_step, changes) or an "
        f"(at_step, changes) pair, got {item!r}"
    )


def check_scene_changes(changes: Iterable[Any]) -> tuple[SceneChange, ...]:
    """``changes`` as SceneChanges ((at_step, dict) pairs accepted), strictly
    increasing in ``at_step``."""
    if isinstance(changes, (SceneChange, Mapping, str)):
        raise ValueError(
            f"scene_changes must be a sequence of SceneChange, got {changes!r}; wrap "
            "a single change in a tuple"
        )
    out = tuple(_scene_change(c) for c in changes)
    steps = [c.at_step for c in out]
    if any(b <= a for a, b in zip(steps, steps[1:], strict=False)):
        raise ValueError(
            f"scene_changes must be sorted by at_step, one change per step, got "
            f"steps {steps}: sort them and merge the changes of one step into one dict"
        )
    return out


def scene_sequence(
    scene: SceneConfig, changes: Sequence[SceneChange]
) -> tuple[SceneConfig, ...]:
    """The scene of each version: ``scene``, then after each change in turn (every
    scheduled scene is checked here, before the run starts)."""
    scenes = [scene]
    for i, change in enumerate(changes):
        try:
            scenes.append(dataclasses.replace(scenes[-1], **change.changes))
        except ValueError as err:
            raise ValueError(
                f"scene_changes[{i}] (at_step={change.at_step}): {err}"
            ) from None
    return tuple(scenes)


class SceneSchedule:
    """The scene over a run: the env steps counted so far, and the scene version
    (the number of changes applied), which together are the checkpointable state."""

    def __init__(self, scene: Any = None, changes: Iterable[Any] = ()):
        self.changes = check_scene_changes(changes)
        self.scenes = scene_sequence(as_scene(scene) or SceneConfig(), self.changes)
        self.steps = 0
        self.version = self._due(0)

    def _due(self, steps: int) -> int:
        return sum(c.at_step <= steps for c in self.changes)

    @property
    def current(self) -> SceneConfig:
        return self.scenes[self.version]

    def advance(self) -> bool:
        """Count one env step; True when a change became due."""
        self.steps += 1
        version = self._due(self.steps)
        changed, self.version = version != self.version, version
        return changed

    def state(self) -> dict[str, int]:
        return {"steps": self.steps, "version": self.version}

    def state_at(self, steps: int) -> dict[str, int]:
        """The state after ``steps`` env steps (a run resumed at that step)."""
        return {"steps": steps, "version": self._due(steps)}

    def set_state(self, state: Mapping[str, int]) -> None:
        steps, version = int(state["steps"]), int(state["version"])
        if steps < 0 or version != self._due(steps):
            raise ValueError(
                f"scene state {dict(state)} does not fit this env's scene_changes "
                f"(at step {steps} they give version {self._due(max(steps, 0))}); "
                "resume with the scene_changes of the run that saved it"
            )
        self.steps, self.version = steps, version


def noise_generator(seed: int | None) -> np.random.Generator:
    """The sensor noise's generator of an env seeded ``seed``: a child stream, so
    that noise never shifts the object placements the env's own generator draws."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])


def add_sensor_noise(
    image: np.ndarray, std: float, rng: np.random.Generator
) -> np.ndarray:
    """``image`` (uint8) plus Gaussian noise of ``std`` (0-255 units), rounded and
    clipped to [0, 255]."""
    noise = rng.standard_normal(image.shape, dtype=np.float32) * np.float32(std)
    return np.clip(np.rint(image + noise), 0, 255).astype(np.uint8)
