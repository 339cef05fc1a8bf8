"""Dataclass configs as command lines: each field's docstring becomes its ``--help``.

A small stand-in for tyro (not among fixrl's dependencies): fields of type bool,
int, float, str, ``Literal[...]`` (its values become the option's choices),
Optional[...] and tuples of those are supported. A numeric field declares its range
in its type, ``Annotated[int, Range(1)]`` (aliases ``PositiveInt``, ...), and
``check_fields`` refuses any field whose value has the wrong type, is outside its
choices or its range, naming the option, the value and what it must be.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import math
import textwrap
import types
import typing
from pathlib import Path
from typing import Annotated


@dataclasses.dataclass(frozen=True)
class Range:
    """The interval a numeric option must lie in (None: unbounded on that side)."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def __contains__(self, value: float) -> bool:
        if self.low is not None and (
            value <= self.low if self.low_open else value < self.low
        ):
            return False
        return self.high is None or (
            value < self.high if self.high_open else value <= self.high
        )

    def __str__(self) -> str:
        low = "-inf" if self.low is None else f"{self.low:g}"
        high = "inf" if self.high is None else f"{self.high:g}"
        return f"{'(' if self.low_open or self.low is None else '['}{low}, {high}" + (
            ")" if self.high_open or self.high is None else "]"
        )


PositiveInt = Annotated[int, Range(1)]
NonNegativeInt = Annotated[int, Range(0)]
PositiveFloat = Annotated[float, Range(0, low_open=True)]
NonNegativeFloat = Annotated[float, Range(0)]


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each field of a dataclass' source."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _base_type(tp):
    origin = typing.get_origin(tp)
    if origin is Annotated:
        return _base_type(typing.get_args(tp)[0])
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return _base_type(args[0])
    return tp


def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def add_dataclass_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One ``--field-name`` option per dataclass field, help from its docstring."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    for field in dataclasses.fields(cls):
        tp = _base_type(hints[field.name])
        flag = "--" + field.name.replace("_", "-")
        kwargs: dict = {
            "dest": field.name,
            "default": argparse.SUPPRESS,
            # argparse %-formats help texts: a literal "30 %" must be escaped
            "help": f"{docs.get(field.name, '')} (default: {field.default!r})".replace(
                "%", "%%"
            ),
        }
        if typing.get_origin(tp) is typing.Literal:
            kwargs.update(choices=typing.get_args(tp), type=str)
        elif typing.get_origin(tp) is tuple:
            kwargs.update(nargs="+", type=_base_type(typing.get_args(tp)[0]))
        elif tp is bool:
            kwargs.update(type=_parse_bool, metavar="BOOL", nargs="?", const=True)
        else:
            kwargs.update(type=tp)
        parser.add_argument(flag, **kwargs)


def dataclass_parser(
    cls: type, presets: dict[str, dict], *, description: str | None, preset_help: str
) -> argparse.ArgumentParser:
    """A parser with ``--preset`` (one of ``presets``) and one option per field."""
    parser = argparse.ArgumentParser(
        description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--preset", choices=sorted(presets), default=argparse.SUPPRESS, help=preset_help
    )
    add_dataclass_arguments(parser, cls)
    return parser


def check_fields(cfg) -> None:
    """Raise a ``ValueError`` naming the option, its value and what it must be, for
    the first field of a dataclass instance with a value of the wrong type, outside
    its ``Literal`` choices or outside its ``Range`` (a config built in Python skips
    argparse's checks; NaN and infinities are refused everywhere)."""
    hints = typing.get_type_hints(type(cfg), include_extras=True)
    for field in dataclasses.fields(cfg):
        problem = _field_problem(hints[field.name], getattr(cfg, field.name))
        if problem:
            flag = "--" + field.name.replace("_", "-")
            raise ValueError(
                f"{field.name} must be {problem}, got {getattr(cfg, field.name)!r} "
                f"({flag})"
            )


def _field_problem(hint, value) -> str | None:
    """What ``value`` must be to fit the type ``hint``, or None when it fits."""
    ranges = [m for m in getattr(hint, "__metadata__", ()) if isinstance(m, Range)]
    within = f" in {ranges[0]}" if ranges else ""
    tp = _base_type(hint)
    if typing.get_origin(tp) is typing.Literal:
        choices = typing.get_args(tp)
        return None if value in choices else f"one of {choices}"
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        ok = isinstance(value, tuple) and len(value) > 0
        ok = ok and all(_field_problem(item, v) is None for v in value)
        return None if ok else f"a non-empty sequence of {item.__name__}"
    if tp is bool:
        return None if isinstance(value, bool) else "true or false"
    if tp is str:
        return None if isinstance(value, str) else "a string"
    number = (int,) if tp is int else (int, float)
    if not isinstance(value, number) or isinstance(value, bool):
        return ("an integer" if tp is int else "a number") + within
    if not math.isfinite(value):
        return "a finite number" + within
    if any(value not in r for r in ranges):
        return f"in {ranges[0]}"
    return None


def build_config(cls: type, overrides: dict, presets: dict[str, dict] | None = None):
    """Instantiate ``cls`` from preset values, then explicit overrides."""
    values = {}
    preset = overrides.pop("preset", None)
    if preset is not None:
        if not presets or preset not in presets:
            raise ValueError(
                f"unknown preset {preset!r}; choose one of {sorted(presets or {})}"
            )
        values.update(presets[preset])
    values.update(overrides)
    hints = typing.get_type_hints(cls)
    for name, value in values.items():
        if (
            isinstance(value, list)
            and typing.get_origin(_base_type(hints[name])) is tuple
        ):
            values[name] = tuple(value)
    return cls(**values)


def save_config(cfg, path: Path) -> None:
    path.write_text(json.dumps(dataclasses.asdict(cfg), indent=2, default=str) + "\n")
