"""Process-level settings that several stages share: the thread counts (torch, numba, numpy's BLAS) of a block of work.

The planners, the evaluation's collision checking and the baselines each run with a thread count
of their own (a 2-core machine runs a policy beside a training job), and must leave the caller's
setting as they found it.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


def _torch():
    """torch if this process has imported it, else None: the planning path runs without torch
    (its ~2 s import is most of a cold ``elmp plan``), and a thread setting must not import it."""
    return sys.modules.get("torch")


def set_threads(n: int) -> None:
    """torch's intra-op threads, numba's parallel workers (the PointNet++ ball query) and numpy's BLAS
    to ``n`` (numba's capped at its pool size, ``NUMBA_NUM_THREADS``): a ``--threads 1`` job then
    keeps to one core in all three. Before torch is imported its setting is ``OMP_NUM_THREADS``,
    which torch reads when it is."""
    _set_torch_numba(n)
    _blas().limit(limits=n, user_api="blas")  # (numpy's BLAS: the policy's numpy step)


def _set_torch_numba(n: int) -> None:
    import numba

    torch = _torch()
    if torch is not None:
        torch.set_num_threads(n)
    else:
        os.environ["OMP_NUM_THREADS"] = str(n)
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))


_CONTROLLER = []


def _blas():
    """The process's threadpoolctl controller (its scan of the loaded libraries, ~1 ms with torch
    loaded, done once; a limit through it then costs ~30 µs). numba's compiled ``np.dot`` (the
    numpy policy step) calls scipy's OpenBLAS, a library apart from numpy's that is loaded only when
    a kernel first links it: it is loaded before the scan, so that its pool is limited too (left at
    two threads, it spins beside another job: a batch-20 numpy step took 160 ms instead of 3 ms)."""
    if not _CONTROLLER:
        import numpy  # noqa: F401  (its BLAS must be loaded to be found)
        import scipy.linalg.cython_blas  # noqa: F401  (numba's np.dot calls it: loaded on first use otherwise)
        from threadpoolctl import ThreadpoolController

        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0]


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with :func:`set_threads` ``(n)`` and numpy's BLAS on ``n`` threads (no change if
    n is None), then restore all three."""
    if n is None:
        yield
        return
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"torch_threads: need a thread count >= 1 or None, got {n!r}")
    import numba

    torch = _torch()
    old_env = os.environ.get("OMP_NUM_THREADS")
    old, old_nb = (torch.get_num_threads() if torch is not None else None), numba.get_num_threads()
    # numpy's BLAS too (the policy's numpy step, :mod:`elmp.policy.fast`): a pool of two threads at
    # batch 1 beside another job doubled the hybrid's time (reports/speed); restored on leaving
    # (torch's and numba's restored after the BLAS pool's: leaving the BLAS limit after numba had
    # changed its pool reset torch's OpenMP threads)
    try:
        with _blas().limit(limits=n, user_api="blas"):
            _set_torch_numba(n)
            yield
    finally:
        if torch is not None:
            torch.set_num_threads(old)
        else:  # (torch not imported on entering: its setting is the environment's again)
            if old_env is None:
                os.environ.pop("OMP_NUM_THREADS", None)
            else:
                os.environ["OMP_NUM_THREADS"] = old_env
            if _torch() is not None:  # imported inside the block: its default, as if imported now
                _torch().set_num_threads(int(old_env) if old_env else max(1, os.cpu_count() or 1))
        numba.set_num_threads(old_nb)
