"""The timing worker: the same timing as in-process, bit for bit; errors raised as in-process;
a dead or silent worker never loses a result; results nobody waits for are dropped; the hybrid's
timed results equal what finish would have timed."""

from __future__ import annotations

import time

import numpy as np
import pytest

from elmp.errors import InputError
from elmp.planning import timing_worker as tw
from elmp.robot.description import panda
from elmp.timing import _limits, time_parameterize

ROBOT = panda()


def _paths():
    rng = np.random.default_rng(1)
    yield np.linspace(ROBOT.neutral, ROBOT.neutral + [0.8, 0.3, -0.2, 0.5, 0.4, -0.3, 1.0], 50)
    yield ROBOT.neutral + np.cumsum(rng.normal(0, 0.05, (60, 7)), 0)
    yield np.repeat(np.linspace(ROBOT.neutral, ROBOT.neutral + 0.3, 10), 3, axis=0)


@pytest.fixture(scope="module")
def worker():
    w = tw.TimingWorker()
    deadline = time.monotonic() + 60
    while not w.ready():
        assert time.monotonic() < deadline, "the timing worker did not start"
        time.sleep(0.05)
    yield w
    w.close()


def test_the_workers_timing_is_the_in_process_timing_bit_for_bit(worker):
    for q in _paths():
        for vs, acs in ((1.0, 1.0), (0.4, 0.7)):
            token = worker.submit(q, *_limits(ROBOT, 0.9, vs, acs), 4)
            assert token is not None
            got = worker.result(token)
            want = time_parameterize(q, ROBOT, velocity_scale=vs, acceleration_scale=acs)
            assert got[0] == "ok"
            for a, b in zip(got[1:], (want.time_from_start, want.velocities, want.accelerations)):
                assert np.array_equal(a, b)


def test_results_are_matched_to_their_requests_and_forgotten_ones_dropped(worker):
    qs = list(_paths())
    tokens = [worker.submit(q, *_limits(ROBOT, 0.9), 4) for q in qs]
    worker.forget(tokens[0])
    # asked in the other order: each gets its own path's timing
    for token, q in reversed(list(zip(tokens[1:], qs[1:]))):
        got = worker.result(token)
        assert np.array_equal(got[1], time_parameterize(q, ROBOT).time_from_start)
    time.sleep(0.2)
    assert worker.ready()  # (reads what came in: the forgotten result is dropped, not kept)
    assert not worker._results and not worker._forgotten


def test_a_path_that_cannot_be_timed_raises_as_in_process(monkeypatch, worker):
    monkeypatch.setattr(tw, "_worker", lambda start=False: worker)
    q = np.asarray(ROBOT.neutral, dtype=float)  # (one configuration as a flat array: not a path)
    with pytest.raises(Exception) as here:
        time_parameterize(q, ROBOT)
    pending = tw.start_timing(q, ROBOT)
    assert pending._token is not None  # (the worker took it, failed, and said so)
    with pytest.raises(type(here.value)):
        pending.result()
    with pytest.raises(InputError) as e:
        tw.start_timing(q, ROBOT, velocity_scale=2.0)  # a bad scale: at once
    assert e.value.field == "velocity_scale"


def test_a_dead_worker_loses_nothing(monkeypatch):
    w = tw.TimingWorker()
    deadline = time.monotonic() + 60
    while not w.ready():
        assert time.monotonic() < deadline
        time.sleep(0.05)
    monkeypatch.setattr(tw, "_worker", lambda start=False: w)
    q = next(_paths())
    pending = tw.start_timing(q, ROBOT)
    w._proc.kill()
    w._proc.join()
    got = pending.result()  # the worker's answer, if it came first, else timed here
    assert np.array_equal(got.time_from_start, time_parameterize(q, ROBOT).time_from_start)
    assert not w.ready() and tw.start_timing(q, ROBOT)._token is None  # no more requests to it


def test_no_worker_when_switched_off(monkeypatch):
    monkeypatch.setenv("ELMP_TIMING_WORKER", "0")
    assert tw._worker(start=True) is None
    q = next(_paths())
    assert np.array_equal(tw.start_timing(q, ROBOT).result().time_from_start,
                          time_parameterize(q, ROBOT).time_from_start)  # fmt: skip


def test_the_hybrid_times_while_verifying_as_finish_would(monkeypatch, worker):
    """plan_and_finish with the hybrid (its results timed by the worker while checked) against the
    same planner's results timed afterwards by finish, at a problem's own and at given scales."""
    import dataclasses

    import elmp
    from elmp.api import finish, plan_and_finish
    from elmp.planning.registry import get_planner

    monkeypatch.setattr(tw, "_worker", lambda start=False: worker)
    problems = elmp.sample_problems("tabletop", 2, seed=9004)
    problems[1] = dataclasses.replace(problems[1], extras={**problems[1].extras, "velocity_scale": 0.5})
    planner = get_planner("hybrid", fallback=None)
    for vs in (None, 0.8):
        ours = plan_and_finish(planner, problems, 3, velocity_scale=vs)
        theirs = finish(problems, planner.plan_many(problems, seed=3), velocity_scale=vs)
        for a, b in zip(ours, theirs):
            assert a.status == b.status
            assert np.array_equal(a.configurations, b.configurations)
            for k in ("time_from_start", "velocities", "accelerations", "joint_names"):
                assert a.extras[k] == b.extras[k], k
            assert a.extras.get("velocity_scale") == b.extras.get("velocity_scale")
        assert ours[1].extras.get("velocity_scale") == (0.5 if vs is None else 0.8)


def test_a_forked_child_never_uses_its_parents_worker(monkeypatch, worker):
    """After a fork the child has the parent's worker object and pipe: it must start its own (or
    time in-process), never send on the parent's pipe."""
    import multiprocessing as mp

    monkeypatch.setattr(tw, "_WORKER", worker)

    def child(conn):
        w = tw._worker()
        conn.send(w is not worker)

    ctx = mp.get_context("fork")
    a, b = ctx.Pipe()
    p = ctx.Process(target=child, args=(b,))
    p.start()
    assert a.recv() is True
    p.join(timeout=30)
    assert worker.ready()  # (the parent's worker still answers the parent)
    q = next(_paths())
    token = worker.submit(q, *_limits(ROBOT, 0.9), 4)
    assert np.array_equal(worker.result(token)[1], time_parameterize(q, ROBOT).time_from_start)
