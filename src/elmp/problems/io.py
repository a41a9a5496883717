"""Reading and writing problem-set files (``docs/formats.md``, format ``elmp.problems/1``).

A problem-set file is UTF-8 JSON::

    {"format": "elmp.problems/1", "robot": "panda", "problems": [{...}, ...], ...}

:func:`load_problems` validates everything and raises :class:`elmp.errors.InputError` whose
message names the file and the field path, e.g.
``my.json: problems[3].target.quaternion: quaternion (w, x, y, z) must have unit norm, got norm 1.2``.
:func:`save_problems` writes atomically (temp file in the same folder, fsync, ``os.replace``), so a
crash never leaves a half-written file behind.

Unknown keys survive a load → save round trip at the top level, per problem, per scene and per
tool (they live in the ``extras`` of :class:`ProblemSet`, :class:`~elmp.types.Problem`,
:class:`~elmp.types.Scene` and :class:`~elmp.tools.tool.Tool`). Unknown keys *inside a single
obstacle or tool primitive* are not kept: primitives have no ``extras``.

A problem's ``"tool"`` may also be given by name only (``"tool": "wrench-3"``); it is then built
with :func:`elmp.tools.make_tool` and written back in full.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

from elmp.errors import InputError, require_key, require_mapping
from elmp.files import atomic_write, json_default, read_json
from elmp.scenes.registry import FAMILIES
from elmp.types import Problem

FORMAT = "elmp.problems/1"

#: environment names of the sampled problem families; imported sets use ``external/<name>``. A
#: problem's ``env`` may be any printable tag (it groups metrics; only sampling needs a family).
ENV_NAMES = frozenset({*FAMILIES, "external"})

_TOP_LEVEL_KEYS = ("format", "robot", "problems")


@dataclass
class ProblemSet:
    """An ordered list of problems for one robot, plus unknown top-level keys (kept on write)."""

    problems: list[Problem]
    robot: str = "panda"
    extras: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.problems)

    def __iter__(self) -> Iterator[Problem]:
        return iter(self.problems)

    def __getitem__(self, i):
        return self.problems[i]

    def by_id(self, problem_id: str) -> Problem:
        for p in self.problems:
            if p.id == problem_id:
                return p
        raise KeyError(problem_id)


# ----------------------------------------------------------------------------- dict <-> ProblemSet


def _make_named_tool(name: str, where: str):
    """Build a tool from its name with ``elmp.tools.make_tool`` (imported lazily)."""
    from elmp.tools.tool import Tool

    if not name:
        raise InputError("a tool name must be a non-empty string", where)
    try:
        from elmp.tools import make_tool
    except ImportError:
        try:
            from elmp.tools.generator import make_tool
        except ImportError:
            raise InputError(
                f"tool {name!r} is given by name, but this installation has no tool generator "
                "(elmp.tools.make_tool); give the tool's primitives instead",
                where,
            ) from None
    try:
        tool = make_tool(name)
    except InputError as e:
        raise InputError(e.message, where) from e
    except (KeyError, ValueError, TypeError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        raise InputError(f"unknown or invalid tool name {name!r}: {msg}", where) from e
    if isinstance(tool, dict):
        tool = Tool.from_dict(tool, where)
    if not isinstance(tool, Tool):
        raise InputError(f"make_tool({name!r}) returned {type(tool).__name__}, not a Tool", where)
    return tool


def _problem_from_dict(d, where: str, robot, base_dir: str | None = None) -> Problem:
    d = require_mapping(d, where)
    tool_name = d.get("tool")
    by_name = isinstance(tool_name, str)
    try:
        p = Problem.from_dict({**d, "tool": None} if by_name else d, where=where, robot=robot, base_dir=base_dir)
    except InputError:
        raise
    except (TypeError, ValueError, AttributeError) as e:  # a validator that slipped: still name the problem
        raise InputError(f"invalid problem: {e}", where) from e
    from elmp.types import OPTIONAL_PROBLEM_KEYS, PROBLEM_KEYS, warn_near_misses

    # (files only: internal re-parses stay quiet)
    warn_near_misses(p.extras, PROBLEM_KEYS + OPTIONAL_PROBLEM_KEYS, where)
    if len(p.env) > 128 or not p.env.isprintable():
        raise InputError(f"a family tag of at most 128 printable characters, got {p.env[:40]!r}", f"{where}.env")
    if by_name:
        p = dataclasses.replace(p, tool=_make_named_tool(tool_name, f"{where}.tool"))
    return p


def problems_from_dict(d, source: str | None = None, only: int | None = None) -> ProblemSet:
    """Validate a parsed problem-set document; errors name ``source`` (a file) and the field.
    ``only``: the set of the one problem at this position (0-based), the others' ids checked for
    duplicates but not parsed (one problem of a large file, at a fraction of the cost)."""
    from elmp.robot.description import get_robot

    base_dir = os.path.dirname(os.path.abspath(source)) if source else None  # point-cloud paths are relative to it
    try:
        d = require_mapping(d, "")
        fmt = require_key(d, "format", "")
        if fmt != FORMAT:
            raise InputError(f"unsupported format {fmt!r}; expected {FORMAT!r}", "format")
        robot_name = d.get("robot", "panda")
        if not isinstance(robot_name, str):
            raise InputError(f"expected a robot name, got {robot_name!r}", "robot")
        robot = get_robot(robot_name)
        items = require_key(d, "problems", "")
        if not isinstance(items, list):
            raise InputError(f"expected a list of problems, got {type(items).__name__}", "problems")
        if only is not None:
            if not 0 <= only < len(items):
                raise InputError(f"out of range: the file holds {len(items)} problems", "index")
            seen: dict = {}  # (the others are not parsed: their raw ids)
            for i, item in enumerate(items):
                pid = item.get("id") if isinstance(item, dict) else None
                if isinstance(pid, str) and seen.setdefault(pid, i) != i and only in (i, seen[pid]):
                    raise InputError(f"duplicate problem id {pid!r} (also problems[{seen[pid]}])", f"problems[{i}].id")
        problems: list[Problem] = []
        first_index: dict[str, int] = {}
        for i in range(len(items)) if only is None else (only,):
            p = _problem_from_dict(items[i], f"problems[{i}]", robot, base_dir)
            if p.id in first_index:
                raise InputError(
                    f"duplicate problem id {p.id!r} (also problems[{first_index[p.id]}])", f"problems[{i}].id"
                )
            first_index[p.id] = i
            problems.append(p)
    except InputError as e:
        raise (e.with_source(source) if source else e) from None
    extras = {k: v for k, v in d.items() if k not in _TOP_LEVEL_KEYS}
    return ProblemSet(problems, robot_name, extras)


def problems_to_dict(ps: ProblemSet | Iterable[Problem]) -> dict:
    """The JSON document of a problem set (``format`` and ``robot`` first, ``problems`` last)."""
    ps = _as_problem_set(ps)
    d: dict = {"format": FORMAT, "robot": ps.robot}
    d.update({k: v for k, v in ps.extras.items() if k not in _TOP_LEVEL_KEYS})
    d["problems"] = [p.to_dict() for p in ps.problems]
    return d


def _as_problem_set(ps) -> ProblemSet:
    if isinstance(ps, ProblemSet):
        return ps
    if isinstance(ps, Problem):
        return ProblemSet([ps])
    return ProblemSet(list(ps))


# ----------------------------------------------------------------------------- files


def load_problems(path, only: int | None = None) -> ProblemSet:
    """Load and validate a problem-set file (see ``docs/formats.md``); ``only``: just the problem
    at that position (:func:`problems_from_dict`)."""
    return problems_from_dict(read_json(path, "problem-set file"), source=str(path), only=only)


def save_problems(problem_set_or_list, path) -> None:
    """Write a problem set (or a list of problems) atomically.

    The document is validated first (so no file that :func:`load_problems` would reject is ever
    written), then written to a temporary file in the target's folder, flushed and fsynced, and
    moved over the target with ``os.replace``. On any failure the old file is untouched and the
    temporary file is removed.
    """
    ps = _as_problem_set(problem_set_or_list)
    src = str(path)
    d = problems_to_dict(ps)
    problems_from_dict(json.loads(json.dumps(d, default=json_default)), source=src)  # never write a bad file

    def write(f):
        try:
            json.dump(d, f, indent=2, ensure_ascii=False, allow_nan=False, default=json_default)
        except ValueError as e:  # NaN / inf in an extra field
            raise InputError(f"cannot write as JSON: {e}", source=src) from None
        f.write("\n")

    atomic_write(path, write)


__all__ = [
    "ENV_NAMES",
    "FORMAT",
    "ProblemSet",
    "load_problems",
    "problems_from_dict",
    "problems_to_dict",
    "save_problems",
]
