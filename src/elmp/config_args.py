"""Command-line flags from configuration dataclasses.

A training verb's defaults and types are declared once, on its configuration dataclass
(:class:`elmp.training.bc.BCConfig`, :class:`elmp.training.apg.APGConfig`, ...): the CLI adds a
flag ``--field-name`` for each field it gives help text for, with the field's type and default,
and builds the configuration back from the parsed arguments. A default changed in the dataclass
is the CLI's default too; ``--help`` shows it.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing


def _scalar(hint) -> tuple[type, bool, bool]:
    """A field's type hint -> (element type, optional, is a tuple)."""
    args = typing.get_args(hint)
    optional = False
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        optional = len(rest) < len(args)
        hint = rest[0] if len(rest) == 1 else hint
        args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple:
        return args[0], optional, True
    return hint, optional, False


def add_config_flags(parser, cls, helps: dict[str, str], choices: dict[str, typing.Sequence] | None = None) -> None:
    """One flag per field of dataclass ``cls`` named in ``helps`` (in the dataclass's order):
    ``--name-with-dashes`` with the field's type, default (a field without one is required) and
    ``choices[name]`` if given. A bool field that defaults to False is a switch; one that defaults
    to True gets ``--name`` / ``--no-name``. A tuple field takes one or more values."""
    choices = choices or {}
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(helps) - names)
    if unknown:  # a help text for a field that does not exist: a typo in the CLI, not user input
        raise ValueError(f"{cls.__name__} has no field(s) {unknown}")
    for f in dataclasses.fields(cls):
        if f.name not in helps:
            continue
        flag = "--" + f.name.replace("_", "-")
        kind, _optional, is_tuple = _scalar(hints[f.name])
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)  # fmt: skip
        text = helps[f.name]
        if kind is bool:
            if default:
                parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=True, help=text)
            else:
                parser.add_argument(flag, action="store_true", help=text)
            continue
        kw = {"type": kind, "help": text + (f" (default: {_show(default)})" if has_default and default is not None
                                             else "")}  # fmt: skip
        if has_default:
            kw["default"] = default
        else:
            kw["required"] = True
        if f.name in choices:
            kw["choices"] = list(choices[f.name])
        if is_tuple:
            kw["nargs"] = "+"
        parser.add_argument(flag, **kw)


def _show(v) -> str:
    if isinstance(v, tuple):
        return " ".join(map(str, v))
    return f"{v:g}" if isinstance(v, float) else str(v)


def config_kwargs(cls, args: argparse.Namespace) -> dict:
    """The fields of ``cls`` that ``args`` holds (those :func:`add_config_flags` added), as
    keyword arguments (tuples for tuple fields)."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if hasattr(args, f.name):
            v = getattr(args, f.name)
            out[f.name] = tuple(v) if _scalar(hints[f.name])[2] and v is not None else v
    return out
