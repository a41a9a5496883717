"""Command-line flags from configuration dataclasses.

A verb's defaults and types are declared once, on its configuration dataclass
(:class:`elmp.training.bc.BCConfig`, :class:`elmp.training.transfer.TransferConfig`,
:class:`elmp.policy.config.ClearanceConfig`, ...): the CLI adds a flag for each field it gives help
text for, with the field's type and default, and builds the configuration back from the parsed
arguments. A default changed in the dataclass is the CLI's default too; ``--help`` shows it.

A field's flag is ``--<prefix><field-name-with-dashes>`` unless ``flags`` names it otherwise (a
flag older than its field keeps its name). With ``unset=True`` the flags default to None and the
configuration is built only when one of them is given (:func:`config_from_flags`): "no flag"
then means "the caller's own default", which may differ from the dataclass's.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing

from elmp.errors import InputError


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


def flag_of(name: str, prefix: str = "", flags: dict[str, str] | None = None) -> str:
    """The flag of field ``name``: ``--`` + ``flags[name]``, else ``--`` + prefix + the name with dashes."""
    return "--" + ((flags or {}).get(name) or prefix + name.replace("_", "-"))


def _dest(flag: str) -> str:
    return flag[2:].replace("-", "_")


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return True, f.default
    if f.default_factory is not dataclasses.MISSING:
        return True, f.default_factory()
    return False, None


def add_config_flags(
    parser,
    cls,
    helps: dict[str, str],
    choices: dict[str, typing.Sequence] | None = None,
    *,
    flags: dict[str, str] | None = None,
    prefix: str = "",
    types: dict[str, typing.Callable] | None = None,
    unset: bool = False,
) -> None:
    """One flag per field of dataclass ``cls`` named in ``helps`` (in the dataclass's order), with
    the field's type (or ``types[name]``), default (a field without one is required) and
    ``choices[name]`` if given; its name from :func:`flag_of`. A bool field that defaults to False
    is a switch; one that defaults to True gets ``--name`` / ``--no-name``. A tuple field takes
    one or more values. ``unset``: every flag defaults to None (the help still shows the
    field's default) and none is required."""
    choices, types = choices or {}, types or {}
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted((set(helps) | set(flags or {}) | set(types) | set(choices)) - names)
    if unknown:  # a help text for a field that does not exist: a typo in the CLI, not user input
        raise ValueError(f"{cls.__name__} has no field(s) {unknown}")
    for f in dataclasses.fields(cls):
        if f.name not in helps:
            continue
        flag = flag_of(f.name, prefix, flags)
        kind, _optional, is_tuple = _scalar(hints[f.name])
        has_default, default = _default(f)
        text = helps[f.name]
        if kind is bool:
            if unset:
                parser.add_argument(flag, dest=_dest(flag), action="store_const", const=True, default=None, help=text)
            elif default:
                parser.add_argument(flag, dest=_dest(flag), action=argparse.BooleanOptionalAction, default=True,
                                    help=text)  # fmt: skip
            else:
                parser.add_argument(flag, dest=_dest(flag), action="store_true", help=text)
            continue
        shown = f" (default: {_show(default)})" if has_default and default is not None else ""
        kw = {"type": types.get(f.name, kind), "help": text + shown, "dest": _dest(flag)}
        if unset:
            kw["default"] = None
        elif has_default:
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


def config_kwargs(
    cls, args: argparse.Namespace, prefix: str = "", flags: dict[str, str] | None = None, names=None
) -> dict:
    """The fields of ``cls`` that ``args`` holds (those :func:`add_config_flags` added with the
    same ``prefix`` and ``flags``; only ``names`` if given, e.g. the helps dict passed there), as
    keyword arguments (tuples for tuple fields)."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if names is not None and f.name not in names:
            continue
        dest = _dest(flag_of(f.name, prefix, flags))
        if hasattr(args, dest):
            v = getattr(args, dest)
            out[f.name] = tuple(v) if _scalar(hints[f.name])[2] and v is not None else v
    return out


def given(cls, args: argparse.Namespace, prefix: str = "", flags: dict[str, str] | None = None) -> dict:
    """The fields of an ``unset`` group whose flags were given (field -> value), in the dataclass's order."""
    return {k: v for k, v in config_kwargs(cls, args, prefix, flags).items() if v is not None}


def config_from_flags(cls, args: argparse.Namespace, prefix: str = "", flags: dict[str, str] | None = None):
    """``cls`` built from the flags of an ``unset`` group that were given (the other fields keep
    the dataclass's defaults); None when none was. A value the dataclass refuses is an
    InputError naming its flag."""
    values = given(cls, args, prefix, flags)
    if not values:
        return None
    try:
        return cls(**values)
    except InputError as e:
        name = next((k for k in values if e.field and (e.field == k or e.field.endswith("." + k))), None)
        raise InputError(e.message, flag_of(name, prefix, flags) if name else e.field) from e
