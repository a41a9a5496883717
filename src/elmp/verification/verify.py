"""Verification: every result is judged by the mesh checker before anyone calls it a success.

(A point-cloud scene is judged by the same checker: the link hulls and tool primitives against
the cloud's points, each a ball of the cloud's radius; see
:meth:`~elmp.robot.mesh_checker.MeshCollisionChecker.check_many`.)

A planner's own opinion (a policy that reached, a classical planner valid under its sphere model)
is kept as ``planner_success`` / ``planner_reason``; :func:`verify` first bounds every joint
step between waypoints by :data:`~elmp.protocol.MAX_JOINT_STEP_RAD` (a longer step is split by
linear points, so no stage returns a jump), then replaces ``success`` with the verdict of the
continuous check of the path a controller executes (:func:`~elmp.verification.collision.
check_trajectory`: the spline the time parameterisation follows, swept without a sampling gap,
environment, tool and self pairs) and the final TCP within 1 cm and 15°, and adds ``status``
(:class:`~elmp.types.PlanStatus`), ``verified_by``, ``verifier``, ``max_joint_step_rad`` and,
for a collision, the first colliding waypoint and pair. :func:`evaluate` in
:mod:`elmp.evaluation.runner` scores with the same record, so ``plan`` and ``evaluate`` can never disagree.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from elmp.protocol import MAX_JOINT_STEP_RAD
from elmp.robot.mesh_checker import CLOUD_OBSTACLE
from elmp.types import PlanResult, PlanStatus, Problem, Trajectory
from elmp.verification.record import TrajectoryRecord, evaluate_trajectory

VERIFIED_BY = "mesh"
#: the check behind every verdict (``verifier`` in a trajectory file)
VERIFIER = "continuous-spline+linear"


def verified_by(scene) -> str:
    """``mesh`` (primitives), ``point_cloud`` (a cloud) or ``mesh+point_cloud`` (both)."""
    if getattr(scene, "cloud", None) is None:
        return VERIFIED_BY
    return "mesh+point_cloud" if scene.has_primitives else "point_cloud"


#: planners' failure reasons (no path) -> status
_REASONS = {
    "start_invalid": PlanStatus.START_INVALID,
    "goal_invalid": PlanStatus.GOAL_INVALID,
    "no_goal_configuration": PlanStatus.UNREACHABLE_TARGET,
    "no_ik_solution": PlanStatus.UNREACHABLE_TARGET,
    "unreachable_target": PlanStatus.UNREACHABLE_TARGET,
    "timeout": PlanStatus.TIMEOUT,
    "no_valid_seed_in_time": PlanStatus.TIMEOUT,
}


def status_of_reason(reason: str | None) -> PlanStatus:
    """The status of a run without a path, from the planner's reason (anything else: no_solution)."""
    return _REASONS.get(str(reason), PlanStatus.NO_SOLUTION)


def first_collision(problem: Problem, record: TrajectoryRecord) -> dict | None:
    """``{"waypoint", "pair", "kind"}`` of the first colliding configuration of a checked path (the
    waypoint it follows; pair = (body, obstacle name) or (body, body)), or None when it is free."""
    col = record.collision or {}
    firsts = [(i, k) for i, k in ((col.get("first_env_index"), "env"), (col.get("first_self_index"), "self"))
              if i is not None]  # fmt: skip
    if not firsts:
        return None
    index, kind = min(firsts)
    pair = col.get(f"first_{kind}_pair") or []
    if kind == "env" and pair:
        pair = [pair[0], _obstacle_label(problem, int(pair[1]))]
    return {"waypoint": index // int(col.get("factor", 3)), "pair": list(pair), "kind": kind}


def _obstacle_label(problem: Problem, index: int) -> str:
    """How a collision pair names obstacle ``index`` of ``problem.scene.obstacles`` (padding
    included), or the scene's cloud (:data:`CLOUD_OBSTACLE`)."""
    if index == CLOUD_OBSTACLE:
        return "point_cloud"
    return problem.scene.obstacles[index].name or f"obstacle[{index}]"


def _pair_names(problem: Problem, rep) -> tuple[list, str] | None:
    """The first colliding pair of a mesh-checker report (its obstacles numbered without padding),
    named, and its kind; None when free."""
    if rep.env_pairs:
        body, o = rep.env_pairs[0]
        scene_index = [i for i, ob in enumerate(problem.scene.obstacles) if not ob.is_padding]
        return [body, _obstacle_label(problem, int(o) if int(o) == CLOUD_OBSTACLE else scene_index[int(o)])], "env"
    if rep.self_pairs:
        return list(rep.self_pairs[0]), "self"
    return None


def explain_failure(problem: Problem, status: PlanStatus, checker=None) -> tuple[str | None, dict | None]:
    """Why a problem has no path, in words and (where a configuration collides) as the pair:
    -> (``failure_reason``, ``collision`` dict or None). ``start_invalid``: the start's colliding
    pair; ``goal_invalid``: the given goal configuration's; ``unreachable_target``: whether the
    pose is out of the arm's reach (no IK solution at all) or every IK solution found collides
    (with the nearest one's pair)."""
    from elmp.robot.mesh_checker import mesh_checker

    mc = checker or mesh_checker()
    if status is PlanStatus.START_INVALID:
        named = _pair_names(problem, mc.check(np.asarray(problem.start), problem.scene, problem.tool))
        if named is None:
            return "the start is refused by the planner's sphere model (the mesh checker finds it free)", None
        pair, kind = named
        return f"the start collides: {pair[0]} with {pair[1]}", {"waypoint": 0, "pair": pair, "kind": kind}
    if status is PlanStatus.GOAL_INVALID and problem.goal_configuration is not None:
        named = _pair_names(problem, mc.check(np.asarray(problem.goal_configuration), problem.scene, problem.tool))
        if named is None:
            return "the planner's sphere model refuses the goal configuration (the mesh checker finds it free)", None
        pair, kind = named
        return f"the goal configuration collides: {pair[0]} with {pair[1]}", {"at": "goal", "pair": pair, "kind": kind}
    if status in (PlanStatus.UNREACHABLE_TARGET, PlanStatus.GOAL_INVALID):
        import torch

        from elmp.robot.ik import collision_free_goals
        from elmp.robot.model import RobotModel

        model = RobotModel(mc.robot, torch.float64)
        any_ik, _ = collision_free_goals(model, problem.target.matrix, np.asarray(problem.start),
                                         lambda Q: np.ones(len(Q), dtype=bool), n_goals=1)  # fmt: skip
        if not len(any_ik):
            return "the target pose is out of the arm's reach: no IK solution within its joint limits", None
        named = _pair_names(problem, mc.check(any_ik[0], problem.scene, problem.tool))
        if named is None:
            return (
                "IK solutions exist and the nearest is free for the mesh checker: the planner's margin refused it",
                None,
            )
        pair, kind = named
        return (f"every IK solution found collides (the nearest: {pair[0]} with {pair[1]})",
                {"at": "goal", "pair": pair, "kind": kind})  # fmt: skip
    return None, None


def status_of_record(record: TrajectoryRecord) -> PlanStatus:
    if record.success:
        return PlanStatus.OK
    if record.has_trajectory and (record.collision or {}).get("invalid"):
        return PlanStatus.INVALID_PATH
    if record.has_trajectory and not (record.collision or {}).get("certified", True):
        return PlanStatus.UNVERIFIED
    if record.env_collision:
        return PlanStatus.ENV_COLLISION
    if record.self_collision:
        return PlanStatus.SELF_COLLISION
    return PlanStatus.NOT_REACHED


def with_verdict(problem: Problem, trajectory: Trajectory, record: TrajectoryRecord) -> Trajectory:
    """``trajectory`` with its :class:`~elmp.types.PlanResult` (from ``record``, the mesh-checked
    :class:`TrajectoryRecord` of this very path); the planner's own verdict (``success`` /
    ``reason`` before verification) is kept as ``planner_success`` / ``planner_reason``, the
    first one when a path is verified twice."""
    ex = trajectory.extras
    if "planner_success" in ex:  # (verifying twice keeps the planner's first word)
        planner_success, planner_reason = bool(ex["planner_success"]), ex.get("planner_reason")
    else:
        planner_success, planner_reason = bool(ex.get("success", False)), ex.get("reason")
    failure_reason = collision = None
    if not trajectory.planned:
        status = status_of_reason(planner_reason)
        failure_reason, collision = explain_failure(problem, status)
    else:
        status = status_of_record(record)
        if status is PlanStatus.INVALID_PATH:
            failure_reason = str(record.collision["invalid"])
        collision = first_collision(problem, record) if status in (
            PlanStatus.ENV_COLLISION, PlanStatus.SELF_COLLISION) else None  # fmt: skip
    q = np.asarray(trajectory.configurations, dtype=np.float64)
    result = PlanResult(
        status=status, verified_by=verified_by(problem.scene),
        verifier=str((record.collision or {}).get("method", VERIFIER)),
        planner_success=planner_success, planner_reason=planner_reason, collision=collision,
        failure_reason=failure_reason,
        max_joint_step_rad=round(float(np.abs(np.diff(q, axis=0)).max(initial=0.0)), 6) if q.ndim == 2 else 0.0,
        position_error=record.position_error_m, rotation_error_deg=record.orientation_error_deg,
    )  # fmt: skip
    return trajectory.with_result(result)


def within_limits_spline(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float,
                         max_rounds: int = 12) -> np.ndarray:  # fmt: skip
    """Waypoints whose executed spline stays within the joint limits (to ``tol``): a clamped cubic
    spline rounds past a limit where a path runs along it (a policy's clamped steps: up to ~9
    mrad at 0.1 rad steps); each round halves the pieces that do, and their neighbours, by their
    waypoints' midpoint (inside the limits), which shrinks the overshoot about in proportion.
    Unchanged when nothing overshoots."""
    from elmp.robot.joint_path import JointPath

    for _ in range(max_rounds):
        path = JointPath(q, "spline")
        if path.n_pieces == 0:
            return q
        v = path._critical_values(np.arange(path.n_pieces), path.knots[:-1], path.knots[1:])  # (4, n, dof)
        over = np.maximum(lower - v.min(axis=0), v.max(axis=0) - upper).max(axis=1)  # (n,)
        bad = np.flatnonzero(over > tol)
        if not len(bad):
            return q
        split = set(np.clip(np.concatenate([bad - 1, bad, bad + 1]), 0, path.n_pieces - 1).tolist())
        u = path.distinct
        rows = []
        for k in range(len(u) - 1):
            rows.append(u[k])
            if k in split:
                rows.append(0.5 * (u[k] + u[k + 1]))
        rows.append(u[-1])
        q = np.array(rows)
    return q


def bounded(trajectory: Trajectory, max_step: float = MAX_JOINT_STEP_RAD, robot=None) -> Trajectory:
    """``trajectory`` with linear points inserted wherever a joint moves more than ``max_step``
    between consecutive waypoints, and where the executed spline would round past a joint limit
    (:func:`within_limits_spline`); ``extras["densified_from"]``: the planner's waypoint count.
    Unchanged when neither happens. ``dt`` is divided by the largest split so the nominal timing
    never asks for more speed than the planner's did."""
    from elmp.robot.description import default_robot
    from elmp.robot.joint_path import bound_steps
    from elmp.verification.collision import SPLINE_LIMIT_TOLERANCE_RAD

    q = np.asarray(trajectory.configurations, dtype=np.float64)
    if q.ndim != 2 or len(q) < 2 or not trajectory.planned:
        return trajectory
    robot = robot or default_robot()
    q2, index = bound_steps(q, max_step)
    split = int(np.diff(index).max()) if len(q2) > len(q) else 1
    if q.shape[1] == robot.dof and robot.within_limits(q).all():
        q3 = within_limits_spline(q2, robot.lower, robot.upper, 0.5 * SPLINE_LIMIT_TOLERANCE_RAD)
        if len(q3) != len(q2):
            split = max(split, int(np.ceil((len(q3) - 1) / max(1, len(q) - 1))))
            q2 = q3
    if len(q2) == len(q) and np.array_equal(q2, q):
        return trajectory
    ex = dict(trajectory.extras)
    ex.setdefault("densified_from", len(q))
    return dataclasses.replace(trajectory, configurations=q2, dt=float(trajectory.dt) / split, extras=ex)


def at_start(problem: Problem, trajectory: Trajectory) -> Trajectory:
    """``trajectory`` whose first waypoint is the problem's start *exactly* where it lies within
    the start tolerance of it (a planner that computes in float32 returns the start rounded by
    ~1e-8 rad; a controller is handed the start it was given). Else unchanged (and the check calls
    the path invalid)."""
    from elmp.verification.collision import START_TOLERANCE_RAD

    q = np.asarray(trajectory.configurations, dtype=np.float64)
    start = np.asarray(problem.start, dtype=np.float64)
    if q.ndim != 2 or not len(q) or q.shape[1] != len(start) or np.array_equal(q[0], start):
        return trajectory
    if np.abs(q[0] - start).max() > START_TOLERANCE_RAD:
        return trajectory
    q = q.copy()
    q[0] = start
    return dataclasses.replace(trajectory, configurations=q)


def prepared(problem: Problem, trajectory: Trajectory, robot=None) -> Trajectory:
    """The path :func:`verify` checks: ``trajectory`` at the problem's exact start
    (:func:`at_start`) and bounded (:func:`bounded`); a run without a path as it is."""
    return bounded(at_start(problem, trajectory), robot=robot) if trajectory.planned else trajectory


def verify(
    problem: Problem, trajectory: Trajectory, checker=None, deadline: float | None = None, is_prepared: bool = False
) -> tuple[Trajectory, TrajectoryRecord]:
    """Bound the steps of ``trajectory`` of ``problem`` (:func:`prepared`; ``is_prepared``: it
    is that already) and check it continuously -> (the trajectory with its verdict, the record).
    ``deadline`` (``time.monotonic()``): past it the check stops and the verdict is ``unverified``."""
    planned = trajectory.planned
    if planned and not is_prepared:
        trajectory = prepared(problem, trajectory, robot=checker.robot if checker is not None else None)
    record = evaluate_trajectory(problem, trajectory if planned else None, checker, deadline=deadline)
    return with_verdict(problem, trajectory, record), record
