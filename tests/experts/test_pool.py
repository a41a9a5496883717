"""The spawn pool behind expert generation and classical-planner evaluation."""

import os

import pytest

from elmp.experts.pool import spawn_map


def _square(tq, rq, offset):
    while (t := tq.get()) is not None:
        rq.put((t, t * t + offset, os.getpid()))


def _die(tq, rq):
    tq.get()
    os._exit(3)


def test_every_task_once_across_workers():
    out = list(spawn_map(_square, (10,), list(range(7)), workers=2))
    assert sorted(r[:2] for r in out) == [(t, t * t + 10) for t in range(7)]
    assert os.getpid() not in {r[2] for r in out}  # never in this process (OMPL must not load here)


def test_no_tasks_start_no_process():
    assert list(spawn_map(_square, (0,), [], workers=4)) == []


def test_dead_workers_are_reported():
    with pytest.raises(RuntimeError, match="all workers died after 0 of 2 jobs"):
        list(spawn_map(_die, (), [1, 2], workers=1, what="jobs"))
