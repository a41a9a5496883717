"""The ``elmp`` command line: one verb per stage, each a thin wrapper over a library function.

One module per verb group (:mod:`~elmp.cli.problems`, :mod:`~elmp.cli.data`, :mod:`~elmp.cli.train`,
:mod:`~elmp.cli.plan`, :mod:`~elmp.cli.deploy`), each with a ``register(sub)`` that adds its
verbs; the flags shared by several verbs are in :mod:`~elmp.cli.options`, the helpers in
:mod:`~elmp.cli.common`. Flags of a verb with a configuration dataclass are generated from it
(:mod:`elmp.cli.flags`): their defaults and help are declared once, on the dataclass.

Every verb has ``--help`` and ``--seed``; failures caused by the input exit with status 2 and a
one-line reason naming the field and the file.
"""

from __future__ import annotations

import argparse
import os
import sys

from elmp.cli.common import EXIT_INPUT, Terminated, check_output_path, printable
from elmp.errors import InputError

__all__ = ["build_parser", "check_output_path", "main", "printable"]

#: the verb groups, in the order ``elmp --help`` lists them
GROUPS = ("problems", "data", "train", "plan", "deploy")


def build_parser() -> argparse.ArgumentParser:
    """The ``elmp`` parser: every group's verbs."""
    import importlib

    from elmp import __version__

    p = argparse.ArgumentParser(prog="elmp", description="Tool-aware neural motion planning for robot arms.")
    p.add_argument("--version", action="version", version=f"elmp {__version__}")
    sub = p.add_subparsers(dest="verb", required=True, metavar="VERB")
    for group in GROUPS:
        importlib.import_module(f"elmp.cli.{group}").register(sub)
    return p


def _input_paths(args) -> list[str]:
    """Existing files named by any argument that is not an output: what an output may not replace."""
    outputs = set(getattr(args, "outputs", ()))
    found = []
    for key, value in vars(args).items():
        if key in outputs or key in ("func", "outputs"):
            continue
        for v in value if isinstance(value, (list, tuple)) else [value]:
            if isinstance(v, str) and v and os.path.isfile(v):
                found.append(v)
    return found


def _check_outputs(args) -> None:
    """Refuse, before any work, an output file that cannot be written or that is one of the inputs
    (each verb names its output files: ``set_defaults(outputs=...)``)."""
    inputs = _input_paths(args)
    for key in getattr(args, "outputs", ()):
        path = getattr(args, key, None)
        if not path:
            continue
        flag = f"--{key.replace('_', '-')}"
        check_output_path(path, flag)
        for src in inputs:
            if os.path.exists(path) and os.path.samefile(path, src):
                raise InputError(f"{path} is an input of this command ({src}); write the output elsewhere", flag)


def _on_sigterm(signum, frame):  # pragma: no cover - exercised through a subprocess test
    raise Terminated()


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> str:
    return printable(f"warning: {message}") + "\n"


def _robot_context(args):
    """The robot a verb works with, as the default robot while it runs: ``--robot`` where the
    verb has it, else the ``"robot"`` of its problem file (``--problems``) or expert file
    (``--data``), else the default robot (None)."""
    from elmp.robot.description import use_robot

    name = getattr(args, "robot", None)
    if name is None and isinstance(getattr(args, "problems", None), str) and os.path.isfile(args.problems):
        from elmp.files import read_json

        d = read_json(args.problems, "problem-set file")
        name = d.get("robot") if isinstance(d, dict) and isinstance(d.get("robot"), str) else None
    if name is None and isinstance(getattr(args, "data", None), str) and os.path.isfile(args.data):
        from elmp.training.bc import expert_robot  # (an expert file: dagger-problems)

        name = expert_robot(args.data)
    return use_robot(name)


def main(argv=None) -> int:
    import signal
    import warnings

    args = build_parser().parse_args(argv)
    verb = args.verb
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (a library caller): leave signals alone
        previous = None
    formatwarning, warnings.formatwarning = warnings.formatwarning, _one_line_warning  # one line, as errors are
    try:
        _check_outputs(args)
        with _robot_context(args):
            return args.func(args)
    except InputError as e:
        print(printable(f"elmp {verb}: error: {e}"), file=sys.stderr)
        return EXIT_INPUT
    except FileNotFoundError as e:
        what = f"{e.filename}: no such file" if e.filename else (str(e) or "no such file")
        print(printable(f"elmp {verb}: error: {what}"), file=sys.stderr)
        return EXIT_INPUT
    except (IsADirectoryError, NotADirectoryError, PermissionError) as e:
        print(printable(f"elmp {verb}: error: {e.filename}: {e.strerror.lower()}"), file=sys.stderr)
        return EXIT_INPUT
    except OSError as e:  # a file that is not what it claims (truncated HDF5, a foreign format), a full disk
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(printable(f"elmp {verb}: error: {msg}"), file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"elmp {verb}: interrupted; nothing half-written was left (rerun a resumable verb to resume)",
              file=sys.stderr)  # fmt: skip
        return 130
    except Terminated:
        print(f"elmp {verb}: terminated; nothing half-written was left (rerun a resumable verb to resume)",
              file=sys.stderr)  # fmt: skip
        return 143
    except (RecursionError, OverflowError, UnicodeError, MemoryError) as e:  # input too deep, large or malformed
        what = {RecursionError: "nested too deeply", OverflowError: "a number out of range",
                MemoryError: "too large for memory"}.get(type(e), "not valid text")  # fmt: skip
        print(printable(f"elmp {verb}: error: the input is {what} ({type(e).__name__})"), file=sys.stderr)
        return EXIT_INPUT
    except Exception as e:
        if os.environ.get("ELMP_DEBUG"):
            raise
        msg = (str(e).splitlines() or [""])[0][:300]
        print(printable(f"elmp {verb}: internal error: {type(e).__name__}: {msg} (ELMP_DEBUG=1 shows the traceback; "
                        "please report it)"), file=sys.stderr)  # fmt: skip
        return 1
    finally:
        warnings.formatwarning = formatwarning
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
