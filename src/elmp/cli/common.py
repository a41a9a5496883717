"""What every verb shares: argument types, progress bars, output checks, safe printing, exit statuses."""

from __future__ import annotations

import argparse
import os
import time

from elmp.errors import InputError

EXIT_INPUT = 2


MAX_PROBLEMS = 1_000_000  # --n: more problems than any benchmark set, and still bounded memory


def seed_arg(text: str) -> int:
    """argparse type of every --seed: an integer in [0, 2^63)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not 0 <= v < 2**63:
        raise argparse.ArgumentTypeError(f"must be in [0, 2^63), got {text}")
    return v


def check_count(n: int, flag: str = "--n") -> None:
    """A problem count: 1 to :data:`MAX_PROBLEMS` (InputError naming ``flag``)."""
    if not 1 <= n <= MAX_PROBLEMS:
        raise InputError(f"must be 1 to {MAX_PROBLEMS:,}, got {n:,}", flag)


def progress_bar(total: int, label: str):
    from elmp.progress import progress_bar

    return progress_bar(label, "rate")


def printable(text) -> str:
    """``text`` with control characters (terminal escapes among them) and lone surrogates
    escaped, so that a name from a file can never drive the terminal it is printed on."""
    import unicodedata

    out = []
    for ch in str(text):
        o = ord(ch)
        if (
            ch in "\n\t"
            or (32 <= o < 127)
            or (o >= 160 and unicodedata.category(ch) not in ("Cc", "Cf", "Cs", "Co", "Cn"))
        ):
            out.append(ch)
        else:  # control, format (bidirectional overrides among them), surrogate, private, unassigned
            out.append(ch.encode("unicode_escape", "backslashreplace").decode("ascii"))
    return "".join(out)


def check_output_path(path: str, flag: str) -> None:
    """Refuse, before any work, an output path that cannot be written: a directory, a device, a
    FIFO or socket (an atomic write would replace it with a regular file), a parent that is a
    file, a parent that cannot be created or written."""
    import stat

    if os.path.isdir(path):
        raise InputError(f"{path} is a directory, not a file", flag)
    if os.path.exists(path) and not stat.S_ISREG(os.stat(path).st_mode):
        raise InputError(f"{path} is not a regular file (a device, FIFO or socket): write to a file", flag)
    parent = os.path.dirname(os.path.abspath(path))
    probe = parent
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise InputError(f"cannot create {path}: {probe} is a file", flag)
    if not os.access(probe, os.W_OK):
        raise InputError(f"cannot write {path}: {probe} is not writable", flag)


def exit_status(trajs) -> int:
    """0 when every result is a verified success, 3 when some is not (the output was written)."""
    return 0 if all(t.success for t in trajs) else 3


def eval_progress(quiet: bool, n: int, label: str):
    """(context manager, progress(stage, done, total)) for plan / evaluate; a no-op when quiet."""
    import contextlib

    if quiet:
        return contextlib.nullcontext(), None
    bar = progress_bar(n, label)
    tasks = {}
    t0 = time.perf_counter()

    def tick(stage, done, total):
        if stage not in tasks:
            tasks[stage] = bar.add_task(stage, total=total, rate="")
        el = time.perf_counter() - t0
        bar.update(tasks[stage], completed=done, rate=f"{stage} {done / el:.2f}/s" if el > 0 else "")

    return bar, tick


def load_eval_problems(path: str, index: int | None = None):
    """The problems of ``--problems PATH`` (only the one at ``index``: ``--index``)."""
    from elmp.problems.io import load_problems

    if not os.path.exists(path):
        raise InputError(f"{path}: no such file", "--problems")
    try:
        ps = load_problems(path, only=index)
    except InputError as e:
        if e.field == "index":
            raise InputError(f"{e.message} (0-based)", "--index", source=path) from None
        raise
    if not ps.problems:
        raise InputError("the problem file holds no problems", "--problems")
    return ps.problems


def where(t) -> str:
    """Where and why a result failed, for one line of output."""
    r = t.result
    col = (r.collision if r else None) or {}
    reason = r.failure_reason if r else None
    if reason:
        return f": {reason}"
    if "waypoint" in col:
        return f" at waypoint {col['waypoint']} ({' / '.join(map(str, col.get('pair', [])))})"
    return ""


class Terminated(Exception):
    """SIGTERM, raised in the main thread so that every ``finally`` and atomic writer cleans up."""
