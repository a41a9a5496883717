"""The one progress bar of every long command: on stderr, so stdout carries only results (a
summary line, a table) and ``elmp plan … > summary.txt`` or a pipe gets no bar in it. It
appears with its first task: a command that fails on its arguments prints its one-line error
and nothing else."""

from __future__ import annotations


def progress_bar(label: str, field: str = "info"):
    """A ``rich`` Progress on stderr, shown from its first ``add_task`` on: label, bar,
    done/total, the task's ``field`` (free text: a rate, a loss), elapsed and remaining time."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    class LazyProgress(Progress):
        _shown = False

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            if self._shown:
                self.stop()

        def start(self) -> None:
            """Recorder and generate-data call start() themselves: the bar is shown by add_task."""

        def add_task(self, *a, **kw):
            if not self._shown:
                self._shown = True
                Progress.start(self)
            return super().add_task(*a, **kw)

        def stop(self) -> None:
            if self._shown:
                super().stop()

    return LazyProgress(
        TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[" + field + "]}"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=Console(stderr=True), transient=False,
    )  # fmt: skip
