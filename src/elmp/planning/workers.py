"""Spawn worker processes for the classical planners (OMPL must never load in the main process:
``ompl==1.7.0`` crashes its process at interpreter exit).

:func:`spawn_map` runs one batch of tasks in fresh workers (expert-data generation,
:mod:`elmp.data.generate`); :class:`WarmPool` keeps its workers between batches, so that a process
that plans again and again (the hybrid's classical fallback, ``elmp.plan``, ``elmp serve``) pays
for starting and warming a worker once (:mod:`elmp.planning`).
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager


@contextmanager
def _main_not_rerun():
    """While workers start: hide the calling script from multiprocessing, so that spawn children
    do not run it again. A spawn child re-imports ``__main__`` (by its ``__spec__`` name or its
    ``__file__``) to find the target; ours live in elmp modules, so nothing there is needed — and
    re-running a script without an ``if __name__ == "__main__":`` guard would plan again inside
    every worker, which multiprocessing refuses (the workers died). Restored afterwards."""
    main = sys.modules.get("__main__")
    saved = {k: getattr(main, k) for k in ("__file__", "__spec__") if main is not None and hasattr(main, k)}
    try:
        if main is not None:
            for k in saved:
                if k == "__spec__":
                    main.__spec__ = None
                else:
                    delattr(main, k)
        yield
    finally:
        for k, v in saved.items():
            setattr(main, k, v)


def spawn_map(worker_main: Callable, args: tuple, tasks: Sequence, workers: int, what: str = "tasks") -> Iterator:
    """Run ``tasks`` in ``min(workers, len(tasks))`` spawn processes; yield each result as it arrives.

    ``worker_main(task_queue, result_queue, *args)`` takes tasks from the queue until ``None`` and
    puts exactly one result per task. Raises RuntimeError naming ``what`` when every worker has
    died before all results came back; workers still alive at the end are joined, then killed."""
    if not tasks:
        return
    ctx = mp.get_context("spawn")
    tq, rq = ctx.Queue(), ctx.Queue()
    k = min(workers, len(tasks))
    procs = [ctx.Process(target=worker_main, args=(tq, rq, *args), daemon=True) for _ in range(k)]
    with _main_not_rerun():
        for p in procs:
            p.start()
    for t in tasks:
        tq.put(t)
    for _ in procs:
        tq.put(None)
    received = 0
    try:
        while received < len(tasks):
            try:
                res = rq.get(timeout=5.0)
            except queue.Empty:
                if not any(p.is_alive() for p in procs):
                    raise RuntimeError(f"all workers died after {received} of {len(tasks)} {what}") from None
                continue
            received += 1
            yield res
    finally:
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()


class WarmPool:
    """``workers`` spawn processes that live between batches.

    ``worker_main(task_queue, result_queue, *args)`` takes ``(token, task)`` items until ``None``
    and puts one ``(token, result)`` per task; the token of each batch keeps a result of an
    interrupted batch out of the next one. One batch at a time (a lock); :meth:`close` stops the
    workers (also at interpreter exit)."""

    def __init__(self, worker_main: Callable, args: tuple, workers: int):
        ctx = mp.get_context("spawn")
        self.tq, self.rq = ctx.Queue(), ctx.Queue()
        self.procs = [ctx.Process(target=worker_main, args=(self.tq, self.rq, *args), daemon=True)
                      for _ in range(int(workers))]  # fmt: skip
        with _main_not_rerun():
            for p in self.procs:
                p.start()
        self._token = 0
        self._lock = threading.Lock()

    def alive(self) -> bool:
        """Every worker still runs (a pool with a dead worker is replaced, not used)."""
        return all(p.is_alive() for p in self.procs)

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def map(self, tasks: Sequence, what: str = "tasks") -> Iterator:
        """Run ``tasks`` on the workers; yield each result as it arrives. RuntimeError naming
        ``what`` when every worker has died before all results came back."""
        with self._lock:
            self._token += 1
            token = self._token
            for t in tasks:
                self.tq.put((token, t))
            received = 0
            while received < len(tasks):
                try:
                    tok, res = self.rq.get(timeout=5.0)
                except queue.Empty:
                    if not any(p.is_alive() for p in self.procs):
                        raise RuntimeError(f"all workers died after {received} of {len(tasks)} {what}") from None
                    continue
                if tok != token:  # left over from a batch that was interrupted
                    continue
                received += 1
                yield res

    def close(self, timeout: float = 5.0) -> None:
        for _ in self.procs:
            try:
                self.tq.put(None)
            except (OSError, ValueError):  # the queue is gone already
                break
        for p in self.procs:
            p.join(timeout=timeout)
            if p.is_alive():
                p.kill()


_KEPT: dict[tuple, WarmPool] = {}  # (worker target, workers) -> the process's pool


def _close_kept() -> None:
    for pool in _KEPT.values():
        pool.close(timeout=2.0)
    _KEPT.clear()


def kept_pool(target: Callable, args: tuple, workers: int) -> WarmPool:
    """The process's :class:`WarmPool` of ``workers`` workers running ``target(tasks, results,
    *args)``: started on first use (``args`` warm it up), kept for later calls, replaced when a
    worker has died, closed at interpreter exit."""
    import atexit

    key = (target, int(workers))
    pool = _KEPT.get(key)
    if pool is not None and pool.alive():
        return pool
    if pool is not None:
        pool.close(timeout=1.0)
    if not _KEPT:
        atexit.register(_close_kept)
    pool = _KEPT[key] = WarmPool(target, args, workers)
    return pool
