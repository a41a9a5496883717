"""The typed outcome of a plan (PlanResult) and the trajectory file that records it."""

import dataclasses
import json

import numpy as np

from elmp.types import RESULT_KEYS, PlanResult, PlanStatus, Trajectory


def _planned(**extras):
    q = np.linspace(0.0, 0.2, 5)[:, None] * np.ones((1, 7))
    return Trajectory("p", q, planner="x", extras={"success": True, "reason": "ok", "has_trajectory": True, **extras})


def test_an_unverified_path_has_no_result_and_is_no_success():
    t = _planned()
    assert t.result is None and not t.verified and not t.success and t.status is None
    assert t.planned and t.planner_success and t.planner_reason == "ok" and t.stage is None


def test_a_result_round_trips_through_the_trajectory_file():
    col = {"waypoint": 3, "pair": ["tool[0]", "shelf"], "kind": "env"}
    r = PlanResult(PlanStatus.ENV_COLLISION, "mesh", "continuous-spline+linear", planner_success=True,
                   planner_reason="ok", collision=col, max_joint_step_rad=0.05, position_error=0.004,
                   rotation_error_deg=2.0)  # fmt: skip
    t = _planned(stage="policy").with_result(r)
    assert (
        t.result == dataclasses.replace(r, stage="policy")
        and not t.success
        and t.status is PlanStatus.ENV_COLLISION
        and t.verified
    )
    assert "reason" not in t.extras and t.planner_success and t.planner_reason == "ok"  # the planner's word kept
    back = Trajectory.from_dict(json.loads(json.dumps(t.to_dict())))
    assert back.result == dataclasses.replace(r, stage="policy") and back.stage == "policy"
    assert back.to_dict()["status"] == "env_collision" and back.result.verified
    assert set(RESULT_KEYS) >= set(r.to_dict())


def test_a_new_verdict_replaces_the_old_one_whole():
    col = {"waypoint": 1, "pair": ["panda_link5", "panda_link7"], "kind": "self"}
    t = _planned().with_result(PlanResult(PlanStatus.SELF_COLLISION, "mesh", "v", collision=col,
                                          failure_reason="x"))  # fmt: skip
    ok = dataclasses.replace(t.with_result(PlanResult(PlanStatus.OK, "cloud", "v")), planning_time_s=0.25)
    assert ok.result.planning_time_s == 0.25 and ok.result.stage is None
    assert ok.success and ok.result.collision is None and ok.result.failure_reason is None
    assert "collision" not in ok.extras and "failure_reason" not in ok.extras and ok.extras["verified_by"] == "cloud"
