"""Verification: a planner's "success" is never the file's success — the mesh checker decides, and
every status (ok, collisions with their first waypoint and pair, not reached, no path) is right."""

from __future__ import annotations

import numpy as np
import pytest

from elmp.errors import InputError
from elmp.types import PlanStatus, Trajectory
from elmp.verification.verify import status_of_reason, verify


def claimed(q, **extras) -> Trajectory:
    """A trajectory whose planner claims success (as the policy did for colliding paths)."""
    return Trajectory("v-0", np.asarray(q, dtype=np.float64), planner="test",
                      extras={"success": True, "reason": "ok", "has_trajectory": True, **extras})  # fmt: skip


def test_a_free_path_that_reaches_is_ok(h):
    tr, rec = verify(h.problem(), claimed(h.line(h.Q0, h.Q1)))
    assert tr.extras["success"] is True and tr.extras["status"] == "ok" and tr.status is PlanStatus.OK
    assert tr.extras["verified_by"] == "mesh" and tr.extras["planner_success"] is True and "collision" not in tr.extras
    assert rec.success and tr.extras["position_error"] < 1e-6


def test_a_colliding_path_is_never_a_success(h):
    mid = (h.Q0 + h.Q1) / 2
    p = h.problem([h.wall_at(mid, "shelf_top")])
    tr, _ = verify(p, claimed(h.line(h.Q0, h.Q1)))
    assert tr.extras["success"] is False and tr.extras["status"] == "env_collision"
    assert tr.extras["planner_success"] is True  # the planner's opinion is kept, apart
    col = tr.extras["collision"]
    assert 0 < col["waypoint"] < 19 and col["pair"][1] == "shelf_top" and col["kind"] == "env"
    # the first collision lies at or after waypoint w, before w + 1: the path up to w is free
    # before it, the path up to w + 1 is not
    from elmp.verification.collision import check_trajectory

    assert check_trajectory(p, h.line(h.Q0, h.Q1)[: col["waypoint"]]).free
    assert not check_trajectory(p, h.line(h.Q0, h.Q1)[: col["waypoint"] + 2]).free


def test_self_collision_and_not_reached(h):
    from elmp.robot.mesh_checker import mesh_checker

    c = mesh_checker()
    rng = np.random.default_rng(0)  # the first of a fixed random sequence that collides with itself
    folded = next(q for q in rng.uniform(c.robot.lower, c.robot.upper, (500, 7))
                  if c.check(q, h.problem().scene, None).self)  # fmt: skip
    tr, _ = verify(h.problem(), claimed(h.line(h.Q0, folded)))
    assert tr.extras["status"] == "self_collision" and tr.extras["collision"]["kind"] == "self"
    tr, _ = verify(h.problem(), claimed(h.line(h.Q0, (h.Q0 + h.Q1) / 2)))
    assert tr.extras["status"] == "not_reached" and tr.extras["success"] is False


def test_runs_without_a_path_keep_the_reason_as_status(h):
    from elmp.planning.base import no_trajectory

    for reason, status in (("start_invalid", "start_invalid"), ("goal_invalid", "goal_invalid"),
                           ("no_goal_configuration", "unreachable_target"), ("no_valid_seed_in_time", "timeout"),
                           ("something odd", "no_solution")):  # fmt: skip
        tr, _ = verify(h.problem(), no_trajectory(h.problem(), "x", reason, 0.1))
        assert tr.extras["status"] == status and tr.extras["success"] is False
    assert status_of_reason("unreachable_target") is PlanStatus.UNREACHABLE_TARGET


def test_trajectory_round_trip_and_bad_status(h):
    tr, _ = verify(h.problem(), claimed(h.line(h.Q0, h.Q1)))
    back = Trajectory.from_dict(tr.to_dict())
    assert back.status is PlanStatus.OK and np.array_equal(back.configurations, tr.configurations)
    d = tr.to_dict()
    d["status"] = "fine"
    with pytest.raises(InputError) as e:
        Trajectory.from_dict(d)
    assert e.value.field == "trajectory.status"


def test_failures_say_why_with_the_pair():
    """start_invalid names the colliding pair; unreachable_target says out of reach or colliding."""
    import dataclasses

    import numpy as np

    import elmp
    from elmp.geometry.primitives import Sphere
    from elmp.robot.compiled import fk_frames
    from elmp.robot.description import default_robot
    from elmp.types import PlanStatus, Pose, Scene
    from elmp.verification.verify import explain_failure

    robot = default_robot()
    [p] = elmp.sample_problems("tabletop", 1, seed=9000)
    c = fk_frames(robot, np.asarray(p.start))[0, robot.frame_index("panda_link4"), :3, 3]
    bad = dataclasses.replace(p, scene=Scene((Sphere(tuple(c), (1.0, 0, 0, 0), 0.05, name="ball"),)))
    reason, col = explain_failure(bad, PlanStatus.START_INVALID)
    assert "the start collides" in reason and col["pair"][1] == "ball" and col["waypoint"] == 0
    far = dataclasses.replace(p, target=Pose((5.0, 0.0, 0.5), (0.0, 1.0, 0.0, 0.0)))
    reason, col = explain_failure(far, PlanStatus.UNREACHABLE_TARGET)
    assert "out of the arm's reach" in reason and col is None
    t = elmp.plan(bad, planner="rrtconnect")
    assert t.extras["status"] == "start_invalid" and "ball" in t.extras["failure_reason"]
    assert t.extras["collision"]["pair"][1] == "ball"


def test_the_false_successes_of_the_3x_check_are_refused_or_made_safe():
    """Real planner paths (the policy's and the hybrid's, code ff74739) that the 3x-interpolated
    mesh check called successes and pybullet finds colliding at <= 0.005 rad per joint (1.4 to
    77 mm deep). Verified now, each is refused with a collision — or, where bounding its jumps
    changed the executed curve, the curve now verified is clean for the same independent audit."""
    import json
    from pathlib import Path

    import numpy as np

    from elmp.problems.io import problems_from_dict
    from elmp.types import Trajectory
    from elmp.verification.audit import audit_path
    from elmp.verification.bullet import BulletWorld
    from elmp.verification.collision import check_configurations, interpolate
    from elmp.verification.verify import verify

    doc = json.loads((Path(__file__).parents[1] / "fixtures" / "false_successes.json").read_text())
    problems = {p.id: p for p in problems_from_dict({"format": "elmp.problems/1", "problems": doc["problems"]})}
    missed_by_3x = refused = 0
    with BulletWorld() as world:
        for entry in doc["paths"]:
            p = problems[entry["problem_id"]]
            q = np.asarray(entry["configurations"])
            env3, self3, _ = check_configurations(p, interpolate(q, 3))
            missed_by_3x += not (env3.any() or self3.any())
            assert audit_path(world, p, q).collides, entry["problem_id"]  # the fixture's claim, re-checked
            v, _ = verify(p, Trajectory(p.id, q, planner=entry["planner"], extras={"success": True}))
            if v.extras["success"]:
                assert v.extras.get("densified_from") == len(q), entry["problem_id"]
                assert not audit_path(world, p, v.configurations).collides, entry["problem_id"]
            else:
                refused += 1
                assert v.extras["status"] in ("env_collision", "self_collision") and v.extras["collision"]["pair"]
    assert missed_by_3x >= len(doc["paths"]) - 1  # the fixture exercises the gap
    assert refused >= len(doc["paths"]) - 2


def test_a_path_along_a_joint_limit_is_refined_until_its_spline_stays_inside():
    """A path that runs along a joint limit (a policy's clamped steps): the spline through its
    waypoints rounds past the limit; verification refines it until it stays within 0.5 mrad, and
    the refined path is what the file holds and the timing follows."""
    import numpy as np

    import elmp
    from elmp.robot.description import default_robot
    from elmp.robot.joint_path import JointPath
    from elmp.types import Problem, Scene, Trajectory
    from elmp.verification.collision import SPLINE_LIMIT_TOLERANCE_RAD
    from elmp.verification.verify import verify

    robot = default_robot()
    [p] = elmp.sample_problems("tabletop", 1, seed=9000)
    hi = robot.upper[4]
    q = np.repeat(robot.neutral[None], 12, axis=0)
    q[:, 4] = np.concatenate([np.linspace(hi - 0.4, hi, 5), np.full(7, hi)])  # up to the limit, then along it
    q[:, 0] = np.linspace(robot.neutral[0], robot.neutral[0] + 0.6, 12)
    lo_, hi_ = JointPath(q).joint_range()
    assert hi_[4] - hi > 1e-3  # the raw spline leaves the limits
    free = Problem("limit-0", "test", Scene(()), None, tuple(q[0]), p.target)
    v, _ = verify(free, Trajectory(free.id, q, extras={"success": True}))
    assert v.extras["densified_from"] == 12 and len(v.configurations) > 12
    lo2, hi2 = JointPath(v.configurations).joint_range()
    assert (hi2 - robot.upper).max() <= SPLINE_LIMIT_TOLERANCE_RAD
    assert (robot.lower - lo2).max() <= SPLINE_LIMIT_TOLERANCE_RAD
    assert v.extras["status"] != "invalid_path"


def test_a_start_rounded_by_float32_is_returned_as_the_start_itself(h):
    """A planner computing in float32 returns the start off by ~1e-8 rad; the verified path starts
    at the problem's start exactly (a controller gets the start it was given); farther is invalid."""
    p = h.problem()
    q = h.line(h.Q0, h.Q1).astype(np.float32).astype(np.float64)
    assert not np.array_equal(q[0], np.asarray(p.start))
    tr, _ = verify(p, claimed(q))
    assert tr.extras["success"] is True and np.array_equal(tr.configurations[0], np.asarray(p.start))
    off = q.copy()
    off[0, 2] += 1e-4
    tr, _ = verify(p, claimed(off))
    assert tr.extras["status"] == "invalid_path" and not np.array_equal(tr.configurations[0], np.asarray(p.start))
