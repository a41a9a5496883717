"""The spawn pool behind expert generation and classical-planner evaluation."""

import os

import pytest

from elmp.planning.workers import spawn_map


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


def _square_tokens(tq, rq, offset):
    while (item := tq.get()) is not None:
        token, t = item
        if t == "die":
            os._exit(3)
        rq.put((token, (t, t * t + offset, os.getpid())))


def test_a_warm_pool_keeps_its_workers_between_batches():
    from elmp.planning.workers import WarmPool

    pool = WarmPool(_square_tokens, (1,), 2)
    try:
        first = list(pool.map(list(range(5))))
        second = list(pool.map([7, 8]))
        assert sorted(r[:2] for r in first) == [(t, t * t + 1) for t in range(5)]
        assert sorted(r[:2] for r in second) == [(7, 50), (8, 65)]
        assert {r[2] for r in first + second} <= set(pool.pids) and pool.alive()
        # a batch abandoned half-way leaves results behind; the next batch never sees them
        it = pool.map([10, 11, 12])
        next(it)
        it.close()
        assert sorted(r[0] for r in pool.map([3])) == [3]
        with pytest.raises(RuntimeError, match="all workers died"):
            list(pool.map(["die", "die", 1]))
        assert not pool.alive()
    finally:
        pool.close()
    assert not any(p.is_alive() for p in pool.procs)


def test_the_classical_planners_reuse_their_warm_workers():
    """Two calls of one OMPL planner in a process: the second runs on the same workers, no new
    process started (the hybrid's fallback used to spawn and warm one per call)."""
    from elmp.planning.classical import OMPLPlanner, _warm_worker_main
    from elmp.planning.workers import _KEPT
    from elmp.problems.sampling import sample_problems

    problems = sample_problems("tabletop", 2, seed=31)
    planner = OMPLPlanner("rrtconnect", workers=1)
    a = planner.plan_many(problems[:1], seed=0)
    pool = _KEPT[(_warm_worker_main, 1)]
    b = planner.plan_many(problems[1:], seed=1)
    assert _KEPT[(_warm_worker_main, 1)] is pool and pool.alive()
    assert a[0].extras.get("has_trajectory") is not None and b[0].problem_id == problems[1].id
