"""The time parameterisation on the second core, while the path is being verified.

A planned path is verified (:func:`elmp.verification.verify.verify`, the continuous check) and
timed (:func:`elmp.timing.time_parameterize`, TOPP-RA); both take milliseconds of Python on the
same waypoints and neither needs the other's result. A process that plans more than once keeps
one warm worker process for the timing (:class:`TimingWorker`): :func:`start_timing` hands it
the waypoints and returns at once, the caller verifies, and :meth:`PendingTiming.result` collects
the timing — the same :func:`~elmp.timing.timed_path` computation, on the same float64 arrays,
so the same numbers as timing in-process. Where no worker is ready (the first plan of a
process, a one-core machine, a worker that died or did not answer), the timing runs in-process
when its result is asked for: the worker only ever saves time, it never changes a result.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import threading

import numpy as np

#: seconds to wait for a worker's timing before computing it here (and retiring the worker)
RESULT_TIMEOUT_S = 10.0
#: timing requests a process makes in-process before it starts a worker (a one-problem run never does)
START_AFTER = 1


def _worker_main(conn) -> None:  # pragma: no cover - runs in the worker process
    from elmp import timing

    timing._toppra()  # imported before "ready": the first request is as fast as the rest
    conn.send(("ready", None))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        token, q, vel, acc, jerk, rounds = msg
        try:
            t = timing.timed_path(q, vel, acc, jerk, rounds)
            conn.send((token, ("ok", t.time_from_start, t.velocities, t.accelerations)))
        except Exception:  # (a path TOPP-RA cannot time: timed again where asked, which raises the error there)
            conn.send((token, ("error",)))


class TimingWorker:
    """One spawn process that times paths (:func:`elmp.timing.timed_path`) on request. Requests
    carry tokens; results are matched to them (a result nobody waits for any more is dropped).
    Thread-safe; :meth:`close` stops it (also at interpreter exit: a daemon process)."""

    def __init__(self):
        from elmp.planning.workers import _main_not_rerun

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_worker_main, args=(child,), daemon=True, name="elmp-timing")
        with _main_not_rerun():
            self._proc.start()
        child.close()
        self._lock = threading.Lock()
        self._ready = False
        self._dead = False
        self._token = 0
        self._results: dict[int, tuple] = {}
        self._forgotten: set[int] = set()
        self.owner = os.getpid()  # (a forked child must not talk on its parent's pipe)

    def ready(self) -> bool:
        """The worker has started and imported what it needs (never blocks)."""
        with self._lock:
            if not self._ready and not self._dead:
                try:
                    while self._conn.poll():
                        self._store(self._conn.recv())
                except (EOFError, OSError):
                    self._dead = True
            return self._ready and not self._dead and self._proc.is_alive()

    def _store(self, msg) -> None:
        token, payload = msg
        if token == "ready":
            self._ready = True
        elif token in self._forgotten:
            self._forgotten.discard(token)
        else:
            self._results[token] = payload

    def submit(self, q: np.ndarray, vel, acc, jerk, rounds: int) -> int | None:
        """Send a timing request -> its token, or None when the worker cannot take it."""
        if not self.ready():
            return None
        with self._lock:
            self._token += 1
            try:
                self._conn.send((self._token, q, vel, acc, jerk, rounds))
            except (OSError, ValueError):
                self._dead = True
                return None
            return self._token

    def result(self, token: int, timeout: float = RESULT_TIMEOUT_S) -> tuple | None:
        """The payload for ``token``: ("ok", times, velocities, accelerations) or ("error",);
        None when the worker died or did not answer within ``timeout`` (it is then retired)."""
        with self._lock:
            while token not in self._results:
                try:
                    if not self._conn.poll(timeout):
                        self._dead = True
                        break
                    self._store(self._conn.recv())
                except (EOFError, OSError):
                    self._dead = True
                    break
            return self._results.pop(token, None)

    def forget(self, token: int) -> None:
        """Nobody waits for ``token`` any more: its result is dropped when it comes."""
        with self._lock:
            if self._results.pop(token, None) is None:
                self._forgotten.add(token)

    @property
    def alive(self) -> bool:
        return not self._dead and self._proc.is_alive()

    def close(self) -> None:
        """Ask the worker to stop (a worker whose pipe is gone already is simply reaped), wait
        briefly, then kill it."""
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(None)
        self._proc.join(timeout=2)
        if self._proc.is_alive():
            self._proc.kill()
        self._dead = True


_WORKER: TimingWorker | None = None
_ASKED = 0
_GUARD = threading.Lock()


def _worker(start: bool = False) -> TimingWorker | None:
    """The process's worker: started at the (START_AFTER + 1)-th request (or now: ``start``),
    replaced when it died; None on a one-core machine or while ``ELMP_TIMING_WORKER=0``."""
    global _WORKER, _ASKED
    if (os.cpu_count() or 1) < 2 or os.environ.get("ELMP_TIMING_WORKER", "1") == "0":
        return None
    with _GUARD:
        _ASKED += 1
        if _WORKER is not None and _WORKER.owner != os.getpid():  # forked: the parent's, not ours
            _WORKER, _ASKED = None, 1
        if _WORKER is not None and not _WORKER.alive:
            _WORKER = None
        if _WORKER is None and (start or _ASKED > START_AFTER):
            _WORKER = TimingWorker()
        return _WORKER


def warm() -> None:
    """Start the process's timing worker now (a server, before its first request), if it has none."""
    _worker(start=True)


class PendingTiming:
    """A timing under way (:func:`start_timing`); :meth:`result` -> :class:`~elmp.timing.TimedPath`."""

    def __init__(self, q, limits, rounds, worker, token):
        self._q, self._limits, self._rounds = q, limits, rounds
        self._worker, self._token = worker, token

    def result(self):
        from elmp.timing import TimedPath, timed_path

        if self._token is not None:
            token, self._token = self._token, None
            got = self._worker.result(token)
            if got is not None and got[0] == "ok":
                return TimedPath(*got[1:])
        return timed_path(self._q, *self._limits, self._rounds)  # (an error is raised here, as in-process)

    def cancel(self) -> None:
        """The path was not kept: its timing is not wanted."""
        if self._token is not None:
            self._worker.forget(self._token)
            self._token = None


def start_timing(configurations, robot, velocity_scale: float = 1.0, acceleration_scale: float = 1.0,
                 fraction: float = 0.9, max_rounds: int = 4) -> PendingTiming:  # fmt: skip
    """Begin :func:`elmp.timing.time_parameterize` of ``configurations`` on the worker (see the
    module docstring) -> PendingTiming. Bad scales raise here, at once."""
    from elmp.timing import _limits

    q = np.ascontiguousarray(configurations, dtype=np.float64)
    limits = _limits(robot, fraction, velocity_scale, acceleration_scale)
    w = _worker()
    token = w.submit(q, *limits, max_rounds) if w is not None else None
    return PendingTiming(q, limits, max_rounds, w, token)
