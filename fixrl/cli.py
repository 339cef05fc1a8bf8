"""Dataclass configs as command lines: each field's docstring becomes its ``--help``.

A small stand-in for tyro (not among fixrl's dependencies): fields of type bool,
int, float, str, ``Literal[...]`` (its values become the option's choices),
Optional[...] and tuples of those are supported. The ranges of the fields and their
check are ``fixrl.options``.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import json
import textwrap
import typing
from pathlib import Path

from fixrl.options import base_type, field_ranges


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each field of a dataclass' source."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, nxt in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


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
    ranges = field_ranges(cls)
    for field in dataclasses.fields(cls):
        tp = base_type(hints[field.name])
        flag = "--" + field.name.replace("_", "-")
        within = f"; range {ranges[field.name]}" if field.name in ranges else ""
        text = f"{docs.get(field.name, '')} (default: {field.default!r}{within})"
        kwargs: dict = {
            "dest": field.name,
            "default": argparse.SUPPRESS,
            # argparse %-formats help texts: a literal "30 %" must be escaped
            "help": text.replace("%", "%%"),
        }
        if typing.get_origin(tp) is typing.Literal:
            kwargs.update(choices=typing.get_args(tp), type=str)
        elif typing.get_origin(tp) is tuple:
            kwargs.update(nargs="+", type=base_type(typing.get_args(tp)[0]))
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
            and typing.get_origin(base_type(hints[name])) is tuple
        ):
            values[name] = tuple(value)
    return cls(**values)


def save_config(cfg, path: Path) -> None:
    path.write_text(json.dumps(dataclasses.asdict(cfg), indent=2, default=str) + "\n")
