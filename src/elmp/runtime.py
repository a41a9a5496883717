"""Process-level settings that several stages share: the torch thread count of a block of work.

The planners, the evaluation's collision checking and the baselines each run with a thread count
of their own (a 2-core machine runs a policy beside a training job), and must leave the caller's
setting as they found it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)`` (no change if n is None), then restore."""
    if n is None:
        yield
        return
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"torch_threads: need a thread count >= 1 or None, got {n!r}")
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)
