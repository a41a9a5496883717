"""Process-level settings that several stages share: the thread counts (torch, numba) of a block of work.

The planners, the evaluation's collision checking and the baselines each run with a thread count
of their own (a 2-core machine runs a policy beside a training job), and must leave the caller's
setting as they found it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


def set_threads(n: int) -> None:
    """torch's intra-op threads and numba's parallel workers (the PointNet++ ball query) to ``n``
    (numba's capped at its pool size, ``NUMBA_NUM_THREADS``): a ``--threads 1`` job then keeps to
    one core in both."""
    import numba

    torch.set_num_threads(n)
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with :func:`set_threads` ``(n)`` (no change if n is None), then restore both."""
    if n is None:
        yield
        return
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"torch_threads: need a thread count >= 1 or None, got {n!r}")
    import numba

    old, old_nb = torch.get_num_threads(), numba.get_num_threads()
    set_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)
        numba.set_num_threads(old_nb)
