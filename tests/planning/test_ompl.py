"""Planners and post-processing. OMPL is only ever imported in worker processes (ompl 1.7.0
crashes at interpreter exit), so planners are exercised through elmp.data.generate."""

import numpy as np
import pytest

from elmp.data.generate import GenerateConfig, SampleSpec, generate, read_rows
from elmp.planning.ompl import PlannerConfig
from elmp.planning.postprocess import (
    RejectedPath,
    postprocess,
    resample_polyline,
    shortcut,
)
from elmp.problems.sampling import sample_problems
from elmp.robot.sphere_checker import SphereChecker
from elmp.timing import uniform_limits_respected


@pytest.mark.parametrize("planner", ["rrtconnect", "bitstar", "aitstar"])
def test_each_planner_solves_easy_problems(planner, tmp_path):
    out = tmp_path / f"{planner}.h5"
    cfg = GenerateConfig(planner=PlannerConfig(planner, time_limit=1.5), workers=2)
    s = generate(SampleSpec("bin", 2, seed=21), str(out), cfg, progress=False)
    rows, _, _ = read_rows(str(out))
    assert s.succeeded >= 1 and all(r["planner"] == planner for r in rows)


def test_unknown_planner_is_an_input_error(tmp_path):
    from elmp.errors import InputError

    with pytest.raises(InputError, match="planner"):
        generate(SampleSpec("bin", 1, seed=0), str(tmp_path / "x.h5"), GenerateConfig(planner=PlannerConfig("prm")))


@pytest.fixture(scope="module")
def free_problem():
    p = sample_problems("tabletop", 1, seed=5, tool="none")[0]
    return p, SphereChecker(p.scene, None)


def test_resample_polyline_is_uniform_by_arc_length():
    path = np.array([[0.0] * 7, [1.0] + [0.0] * 6, [1.0, 1.0] + [0.0] * 5])
    r = resample_polyline(path, 5)
    np.testing.assert_allclose(np.linalg.norm(np.diff(r, axis=0), axis=1), 0.5, atol=1e-12)
    np.testing.assert_allclose(r[[0, -1]], path[[0, -1]])


def test_shortcut_never_lengthens_and_stays_valid(free_problem):
    p, c = free_problem
    rng = np.random.default_rng(1)
    start, goal = np.asarray(p.start), np.asarray(p.goal_configuration)
    # a detour through a valid midpoint
    mids = rng.uniform(c.lower, c.upper, (500, 7))
    mid = next(m for m in mids if c.valid(m) and c.motion_valid(start, m) and c.motion_valid(m, goal))
    path = np.stack([start, mid, goal])
    short = shortcut(path, c, rng, 50)
    length = lambda x: np.linalg.norm(np.diff(x, axis=0), axis=1).sum()  # noqa: E731
    assert length(short) <= length(path) + 1e-12 and c.path_valid(short)
    traj, dt, _ = postprocess(path, c, rng)
    assert traj.shape == (50, 7) and c.path_valid(traj) and uniform_limits_respected(traj, dt)
    np.testing.assert_allclose(traj[[0, -1]], path[[0, -1]])


def test_invalid_raw_path_is_rejected_with_a_reason(free_problem):
    p, c = free_problem
    bad = np.stack([np.asarray(p.start), c.upper + 0.1])
    with pytest.raises(RejectedPath) as e:
        postprocess(bad, c, np.random.default_rng(0))
    assert e.value.reason == "raw_path_invalid"


def _grazed_problem(clearance: float):
    """A problem whose straight start -> goal line passes ``clearance`` from a ball (found by
    adjusting the ball along the TCP's outward direction), with both ends far from it."""
    from elmp.robot.compiled import fk_frames
    from elmp.robot.description import default_robot
    from elmp.types import Problem

    robot = default_robot()
    q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
    q1 = np.array([1.0, -0.1, 0.0, -2.0, 0.0, 2.0, 0.785])
    path = q0 + np.linspace(0, 1, 400)[:, None] * (q1 - q0)
    tcp = fk_frames(robot, (q0 + q1) / 2)[0, robot.frame_index(robot.tcp), :3, 3]
    out = np.array([tcp[0], tcp[1], 0.0]) / np.linalg.norm(tcp[:2])
    centre, radius = tcp + 0.2 * out, 0.05

    def make(c):
        ball = {"type": "sphere", "name": "ball", "center": list(c), "radius": radius}
        return Problem.from_dict({"id": "graze", "env": "tabletop", "scene": {"obstacles": [ball]}, "tool": None,
                                  "start": list(q0), "goal_configuration": list(q1),
                                  "target": {"position": [0.5, 0, 0.5], "quaternion": [0, 1, 0, 0]}})  # fmt: skip

    for _ in range(6):  # the path's clearance is 1-Lipschitz in the ball's position
        p = make(centre)
        c = SphereChecker(p.scene, None, env_margin=0.0)
        d = min(c.clearances(q)[0] for q in path)
        centre = centre - (d - clearance) * out
    return make(centre), q0, q1


def test_rrtconnect_rescue_run_plans_at_the_smaller_margin(monkeypatch):
    """When the first run finds no path at env_margin, the restart budget buys one run at
    rescue_margin; the path is post-processed and reported at that margin. (OMPL itself is
    replaced here: it crashes the test process at exit. The fake finds a path only when the
    margin allows the straight line, as a planner would.)"""
    from elmp.planning import ompl as planners

    p, q0, q1 = _grazed_problem(0.005)
    calls = []

    def fake_ompl(checker, start, goal, cfg, rng):
        calls.append(checker.env_margin)
        return (np.stack([start, goal]), 0.01) if checker.motion_valid(start, goal) else (None, 0.02)

    monkeypatch.setattr(planners, "_ompl_plan", fake_ompl)
    cfg = PlannerConfig(env_margin=0.01)
    r = planners.plan(p, cfg, 0)
    assert not r.success and r.reason == "no_solution" and calls == [0.01] and r.env_margin == 0.01
    calls.clear()
    r = planners.plan(p, PlannerConfig(env_margin=0.01, rescue_margin=0.002), 0)
    assert r.success and r.env_margin == 0.002 and calls == [0.01, 0.002]
    assert SphereChecker(p.scene, None, env_margin=0.002).path_valid(r.trajectory.astype(np.float64))
    assert not SphereChecker(p.scene, None, env_margin=0.01).path_valid(r.trajectory.astype(np.float64))
    calls.clear()  # a rescue below the clearance fails like the first run
    r = planners.plan(_grazed_problem(0.001)[0], PlannerConfig(env_margin=0.01, rescue_margin=0.002), 0)
    assert not r.success and calls == [0.01, 0.002]


def test_rescue_margin_steps_down_the_ladder():
    from elmp.planning.classical import rescue_margin

    assert rescue_margin(0.01) == 0.002 and rescue_margin(0.005) == 0.002
    assert rescue_margin(0.002) == 0.0 and rescue_margin(0.0) is None
