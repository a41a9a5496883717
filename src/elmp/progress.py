"""The one progress bar of every long command: on stderr, so stdout carries only results (a
summary line, a table) and ``elmp plan … > summary.txt`` or a pipe gets no bar in it."""

from __future__ import annotations


def progress_bar(label: str, field: str = "info"):
    """A started-on-demand ``rich`` Progress on stderr: label, bar, done/total, the task's
    ``field`` (free text: a rate, a loss), elapsed and remaining time."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[" + field + "]}"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=Console(stderr=True), transient=False,
    )  # fmt: skip
