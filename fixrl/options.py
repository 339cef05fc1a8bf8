"""Typed option ranges, and the check that refuses a value of the wrong type or range.

A numeric field of a config dataclass declares its range in its type,
``Annotated[int, Range(1)]`` (aliases ``PositiveInt``, ``NonNegativeInt``, ...), so
that the range sits beside the default and the docstring. ``check_fields`` walks a
dataclass instance and raises a ``ValueError`` naming the option (and its flag), the
value and what it must be; ``check_value`` does the same for one keyword argument.
"""

from __future__ import annotations

import dataclasses
import math
import os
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


NON_EMPTY = "non-empty"
"""Mark of a tuple option that needs at least one item: ``Annotated[tuple[str, ...],
NON_EMPTY]``."""

PositiveInt = Annotated[int, Range(1)]
NonNegativeInt = Annotated[int, Range(0)]
PositiveFloat = Annotated[float, Range(0, low_open=True)]
NonNegativeFloat = Annotated[float, Range(0)]


def base_type(tp):
    origin = typing.get_origin(tp)
    if origin is Annotated:
        return base_type(typing.get_args(tp)[0])
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return base_type(args[0])
    return tp


def field_ranges(cls: type) -> dict[str, Range]:
    """The ``Range`` each field of a dataclass declares in its type (``--help``)."""
    out = {}
    for name, hint in typing.get_type_hints(cls, include_extras=True).items():
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            hint = next(a for a in typing.get_args(hint) if a is not type(None))
        found = [m for m in getattr(hint, "__metadata__", ()) if isinstance(m, Range)]
        if found:
            out[name] = found[0]
    return out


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


def check_value(name: str, value, hint) -> None:
    """``check_fields`` for one keyword argument ``name`` of type ``hint``."""
    problem = _field_problem(hint, value)
    if problem:
        raise ValueError(f"{name} must be {problem}, got {value!r}")


def _field_problem(hint, value) -> str | None:
    """What ``value`` must be to fit the type ``hint``, or None when it fits (types
    other than bool, int, float, str, Literal and tuples of them are not checked)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None and len(args) < len(typing.get_args(hint)):
            return None  # Optional[...] and None given
        problems = [_field_problem(a, value) for a in args]
        if None in problems:
            return None  # fits one of the types
        return problems[0] + (
            " (or None)" if len(args) < len(typing.get_args(hint)) else ""
        )
    marks = getattr(hint, "__metadata__", ())
    ranges = [m for m in marks if isinstance(m, Range)]
    within = f" in {ranges[0]}" if ranges else ""
    tp = base_type(hint)
    if typing.get_origin(tp) is typing.Literal:
        choices = typing.get_args(tp)
        return None if value in choices else f"one of {choices}"
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        ok = isinstance(value, tuple) and (len(value) > 0 or NON_EMPTY not in marks)
        ok = ok and all(_field_problem(item, v) is None for v in value)
        some = "a non-empty sequence" if NON_EMPTY in marks else "a sequence"
        return None if ok else f"{some} of {getattr(item, '__name__', item)}"
    if tp is bool:
        return None if isinstance(value, bool) else "true or false"
    if tp is str:
        return None if isinstance(value, str) else "a string"
    if tp is Path:
        return None if isinstance(value, (str, os.PathLike)) else "a path"
    if tp not in (int, float):
        return None
    number = (int,) if tp is int else (int, float)
    if not isinstance(value, number) or isinstance(value, bool):
        return ("an integer" if tp is int else "a number") + within
    if not math.isfinite(value):
        return "a finite number" + within
    if any(value not in r for r in ranges):
        return f"in {ranges[0]}"
    return None
