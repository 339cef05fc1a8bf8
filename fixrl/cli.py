"""Every command line of fixrl: a dataclass whose field docstrings are its ``--help``.

``parse(Options, argv)`` is the one way a recipe, ``python -m fixrl.*``, a benchmark
or a study reads its command line: one ``--field-name`` per field, bool fields as
``--flag`` / ``--flag false``, ``Literal[...]`` values as choices, tuples as
``--field a b c``, and every value checked against its type and ``Range``
(``fixrl.options``) before any work starts. A small stand-in for tyro, which is not
among fixrl's dependencies; fields of type bool, int, float, str, Path,
``Literal[...]``, Optional[...] (``none`` on the command line) and tuples of
those are supported.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import sys
import textwrap
import types
import typing

from fixrl.options import base_type, check_fields, check_value, field_ranges


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each field of a dataclass' source, its dataclass
    bases' fields included (an options class may extend a config)."""
    docs = {}
    for base in reversed(cls.__mro__):
        if dataclasses.is_dataclass(base) and base is not cls:
            docs.update(_own_field_docs(base))
    return {**docs, **_own_field_docs(cls)}


def _own_field_docs(cls: type) -> dict[str, str]:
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


_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")
_BOOL_WORDS = _TRUE + _FALSE


def _parse_bool(text: str) -> bool:
    if text.lower() in _TRUE:
        return True
    if text.lower() in _FALSE:
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def _item_type(hint):
    """argparse's type of a tuple option's items: each item read, then checked
    against its own ``Range`` (``check_fields`` would only say the sequence is
    wrong, not which item nor its range)."""
    tp = base_type(hint)

    def read(text: str):
        value = tp(text)
        try:
            check_value("each value", value, hint)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from err
        return value

    read.__name__ = tp.__name__  # argparse's "invalid float value: 'x'"
    return read


POSITIONAL = "positional"
"""Mark of a field read as a positional argument: ``Annotated[Path, POSITIONAL]``
(required when the field has no default)."""


def add_dataclass_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One ``--field-name`` option per dataclass field, help from its docstring."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    extras = typing.get_type_hints(cls, include_extras=True)
    ranges = field_ranges(cls)
    for field in dataclasses.fields(cls):
        tp = base_type(hints[field.name])
        required = (
            field.default is dataclasses.MISSING
            and field.default_factory is dataclasses.MISSING
        )
        within = f"; range {ranges[field.name]}" if field.name in ranges else ""
        default = "required" if required else f"default: {field.default!r}"
        text = f"{docs.get(field.name, '')} ({default}{within})"
        # argparse %-formats help texts: a literal "30 %" must be escaped
        kwargs: dict = {"help": text.replace("%", "%%")}
        if POSITIONAL in getattr(extras[field.name], "__metadata__", ()):
            names = [field.name]
            if not required:
                kwargs.update(nargs="?", default=field.default)
        else:
            names = ["--" + field.name.replace("_", "-")]
            kwargs.update(dest=field.name, required=required)
            if not required:
                kwargs.update(default=argparse.SUPPRESS)
        if typing.get_origin(tp) is typing.Literal:
            kwargs.update(choices=typing.get_args(tp), type=str)
        elif typing.get_origin(tp) is tuple:
            item = typing.get_args(base_type(extras[field.name]))[0]
            if typing.get_origin(item) is typing.Literal:  # each item a choice
                kwargs.update(nargs="+", choices=typing.get_args(item), type=str)
            else:
                kwargs.update(nargs="+", type=_item_type(item))
        elif tp is bool:
            kwargs.update(type=_parse_bool, metavar="BOOL", nargs="?", const=True)
        elif _optional(hints[field.name]):  # "none" gives None
            kwargs.update(type=_or_none(tp), metavar=tp.__name__.upper())
        else:
            kwargs.update(type=tp)
        parser.add_argument(*names, **kwargs)


def _optional(hint) -> bool:
    """Whether a field's type admits None (``X | None``)."""
    return typing.get_origin(hint) in (typing.Union, types.UnionType) and (
        type(None) in typing.get_args(hint)
    )


def _or_none(tp):
    """argparse's type of an optional field: ``none`` (any case) reads as None."""

    def read(text: str):
        return None if text.lower() == "none" else tp(text)

    read.__name__ = tp.__name__  # argparse's "invalid float value: 'x'"
    return read


def dataclass_parser(
    cls: type,
    presets: dict[str, dict] | None = None,
    *,
    description: str | None = None,
    preset_help: str = "a set of defaults",
    prog: str | None = None,
) -> argparse.ArgumentParser:
    """A parser with one option per field, and ``--preset`` when ``presets`` given."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    if presets:
        parser.add_argument(
            "--preset",
            choices=sorted(presets),
            default=argparse.SUPPRESS,
            help=preset_help,
        )
    add_dataclass_arguments(parser, cls)
    return parser


def parse(
    cls: type,
    argv: list[str] | None = None,
    *,
    description: str | None = None,
    presets: dict[str, dict] | None = None,
    preset_help: str = "a set of defaults",
    prog: str | None = None,
):
    """A ``cls`` instance from a command line (``sys.argv`` when ``argv`` is None):
    a preset's values, then the flags given, every field checked (a bad value exits
    here with a message naming the option, the value and its range)."""
    parser = dataclass_parser(
        cls, presets, description=description, preset_help=preset_help, prog=prog
    )
    argv = sys.argv[1:] if argv is None else list(argv)
    values = vars(parser.parse_args(_switches(cls, argv)))
    try:  # a config that checks itself in __post_init__ raises while it is built
        cfg = build_config(cls, values, presets)
        check_fields(cfg)
    except ValueError as err:
        parser.error(str(err))
    return cfg


def _switches(cls: type, argv: list[str]) -> list[str]:
    """``argv`` with ``true`` after each bool flag followed by a word that is not a
    bool, when ``cls`` has positional fields: argparse would take the word as the
    flag's value and refuse it, so ``--trust PATH`` reads PATH as the positional."""
    hints = typing.get_type_hints(cls, include_extras=True)
    marks = [getattr(hint, "__metadata__", ()) for hint in hints.values()]
    if not any(POSITIONAL in m for m in marks):
        return argv
    flags = {
        "--" + name.replace("_", "-")
        for name, hint in hints.items()
        if base_type(hint) is bool
    }
    out = []
    for i, word in enumerate(argv):
        out.append(word)
        if word == "--":
            return out + argv[i + 1 :]
        following = argv[i + 1] if i + 1 < len(argv) else "-"
        if word in flags and not following.startswith("-"):
            if following.lower() not in _BOOL_WORDS:
                out.append("true")
    return out


def usage_error(cls: type, message: str, *, prog: str | None = None) -> typing.NoReturn:
    """Exit as ``parse(cls)`` does on a bad value (usage line, message, status 2), for
    a check that needs more than the values themselves, e.g. a file they name."""
    dataclass_parser(cls, prog=prog).error(message)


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
