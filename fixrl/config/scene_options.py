"""The learner's scene options as command-line words (beyond the paper).

``--scene distractors=4 table=checker`` sets ``SceneConfig`` fields for the scene a
run starts in; ``--scene-changes 50000:light_intensity=0.6 50000:light_azimuth_deg=30``
schedules changes at training steps (the words of one step make one change). Each
value is read with its field's type; ``none`` is None. The evaluation runs in the
scene after the last change, and the autoencoders always learn the starting scene
(the paper's frozen detector): what happens to the reward when the scene changes
under it is the question this option lets one ask.
"""

from __future__ import annotations

import typing
from collections.abc import Sequence

from fixrl.envs.scene_variation import (
    SCENE_FIELDS,
    SceneChange,
    SceneConfig,
    scene_sequence,
)
from fixrl.options import base_type

_HINTS = typing.get_type_hints(SceneConfig)


def _field_value(name: str, text: str, option: str):
    if name not in SCENE_FIELDS:
        raise ValueError(
            f"{option}: {name!r} is not a scene field; use some of {list(SCENE_FIELDS)}"
        )
    if text.lower() == "none":
        return None
    tp = base_type(_HINTS[name])
    try:
        return tp(text) if tp in (int, float) else text
    except ValueError:
        raise ValueError(f"{option}: {name}={text!r} must be a {tp.__name__}") from None


def _assignments(words: Sequence[str], option: str) -> dict:
    values = {}
    for word in words:
        name, sep, text = word.partition("=")
        if not sep or not name:
            raise ValueError(
                f"{option}: {word!r} must be field=value, e.g. distractors=4"
            )
        values[name] = _field_value(name, text, option)
    return values


def parse_scene(words: Sequence[str]) -> SceneConfig:
    """``--scene`` words as a ``SceneConfig`` (no words: the paper's scene)."""
    try:
        return SceneConfig(**_assignments(words, "--scene"))
    except ValueError as err:
        raise ValueError(f"--scene {' '.join(words)}: {err}") from None


def parse_scene_changes(words: Sequence[str]) -> tuple[SceneChange, ...]:
    """``--scene-changes`` words (``STEP:field=value``) as SceneChanges, one per
    step, in step order."""
    by_step: dict[int, dict] = {}
    for word in words:
        step, sep, assignment = word.partition(":")
        if not sep or not step.isdigit():
            raise ValueError(
                f"--scene-changes: {word!r} must be STEP:field=value with STEP a "
                "training step >= 0, e.g. 50000:light_intensity=0.6"
            )
        change = _assignments([assignment], "--scene-changes")
        by_step.setdefault(int(step), {}).update(change)
    return tuple(SceneChange(s, c) for s, c in sorted(by_step.items()))


def scene_at(
    start: SceneConfig, changes: Sequence[SceneChange], step: int | None
) -> SceneConfig:
    """The scene in effect at training step ``step`` (None: after every change);
    every scheduled scene is checked on the way."""
    scenes = scene_sequence(start, changes)
    due = len(changes) if step is None else sum(c.at_step <= step for c in changes)
    return scenes[due]
