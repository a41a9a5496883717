"""The one-call planning API: ``elmp.plan(problem) -> Trajectory``, every result verified.

    import elmp
    [problem] = elmp.sample_problems("cubby", 1, seed=9000)
    traj = elmp.plan(problem)                       # the hybrid planner on the shipped model
    traj.extras["success"], traj.status             # the mesh checker's verdict, PlanStatus

Safe in a plain script (no ``if __name__ == "__main__":`` needed): the classical planners'
worker processes never re-run the calling script (:func:`elmp.planning.workers.spawn_map`).
"""

from __future__ import annotations

from elmp.errors import InputError
from elmp.types import Pose, Problem, Scene, Trajectory


def plan_many(problems, planner: str = "hybrid", checkpoint=None, seed: int = 0, velocity_scale: float | None = None,
              acceleration_scale: float | None = None, robot=None, **options) -> list[Trajectory]:  # fmt: skip
    """Plan ``problems`` (Problems or a ProblemSet) with ``planner`` (a name of
    :data:`elmp.planning.registry.PLANNER_NAMES`; ``checkpoint`` the model of ``hybrid`` and
    ``policy``) -> one verified :class:`~elmp.types.Trajectory` per problem, in order: its
    ``extras["success"]`` / ``status`` are the mesh checker's verdict, and it is timed
    (``time_from_start``, ``velocities``, ``accelerations``, :mod:`elmp.timing`) at
    ``velocity_scale`` / ``acceleration_scale`` of the limits (in (0, 1]; None: the problem's own
    ``velocity_scale`` / ``acceleration_scale`` keys, else 1). ``options`` are the planner's (e.g.
    ``time_limit``, ``workers``). An infeasible problem gets its status; it never stops the others.
    ``robot`` (a name of ``elmp robots`` or a description file): the robot the problems are for;
    default a ProblemSet's own ``robot``, else the default robot (:func:`elmp.robot.description.use_robot`)."""
    from elmp.robot.description import use_robot

    if robot is None and getattr(problems, "robot", "panda") != "panda":
        robot = problems.robot
    with use_robot(robot):
        return _plan_many(problems, planner, checkpoint, seed, velocity_scale, acceleration_scale, options)


def _plan_many(problems, planner, checkpoint, seed, velocity_scale, acceleration_scale, options) -> list[Trajectory]:
    from elmp.planning.base import as_problems
    from elmp.planning.registry import get_planner

    problems = as_problems(problems)
    from elmp.timing import check_scale

    for name, v in (("velocity_scale", velocity_scale), ("acceleration_scale", acceleration_scale)):
        if v is not None:
            check_scale(v, name)
    p = _planner(get_planner, planner, checkpoint, options)
    return plan_and_finish(p, problems, seed, velocity_scale, acceleration_scale)


def plan_and_finish(planner, problems, seed: int = 0, velocity_scale: float | None = None,
                    acceleration_scale: float | None = None, **plan_options) -> list[Trajectory]:  # fmt: skip
    """``planner.plan_many(problems, seed, **plan_options)`` then :func:`finish`; a planner that
    can time its results while it verifies them (``times_while_verifying``: the hybrid) is given
    each problem's scales and does so — the same timing, overlapped with the check on the second
    core (:mod:`elmp.planning.timing_worker`)."""
    from elmp.timing import scales_of

    if not getattr(planner, "times_while_verifying", False):
        return finish(problems, planner.plan_many(problems, seed=seed, **plan_options), velocity_scale,
                      acceleration_scale)  # fmt: skip
    scales = [scales_of(p.extras, velocity_scale, acceleration_scale, f"{p.id}.") for p in problems]
    out = planner.plan_many(problems, seed=seed, timing=scales, **plan_options)
    return finish(problems, out, velocity_scale, acceleration_scale, timed=["time_from_start" in t.extras for t in out])


_PLANNERS: dict = {}  # (name, checkpoint and its file's state, options) -> a built planner, kept warm
MAX_KEPT_PLANNERS = 4


def _planner(get_planner, name, checkpoint, options):
    """The planner ``get_planner`` builds for these arguments, built once per process and kept
    (its model, checkers and warm-up are what a later call would otherwise pay again); a
    checkpoint file that changed on disk is loaded anew."""
    import os

    from elmp.robot.description import robot_ref

    try:
        key = (name, checkpoint, os.stat(checkpoint).st_mtime_ns if isinstance(checkpoint, (str, os.PathLike))
               and os.path.exists(checkpoint) else None, repr(sorted(options.items())), robot_ref())  # fmt: skip
        hash(key)
    except TypeError:  # options that cannot be a key: build every time
        return get_planner(name, checkpoint=checkpoint, **options)
    if key not in _PLANNERS:
        if len(_PLANNERS) >= MAX_KEPT_PLANNERS:
            _PLANNERS.pop(next(iter(_PLANNERS)))
        _PLANNERS[key] = get_planner(name, checkpoint=checkpoint, **options)
    return _PLANNERS[key]


def finish(problems, trajectories, velocity_scale: float | None = None, acceleration_scale: float | None = None,
           timed=None) -> list[Trajectory]:  # fmt: skip
    """What every planned result goes through before a user sees it: verification (unless the
    planner verified it with the same check: hybrid) and a time parameterisation (at the given
    scales, else each problem's own ``velocity_scale`` / ``acceleration_scale``, else 1) — unless
    ``timed[i]``: the planner timed result i at those scales already (:func:`plan_and_finish`)."""
    from elmp.timing import scales_of, with_timing
    from elmp.verification.verify import verify

    out = []
    for i, (p, t) in enumerate(zip(problems, trajectories)):
        v = t if t.verified else verify(p, t)[0]
        done = timed is not None and timed[i]
        out.append(v if done else with_timing(v, **scales_of(p.extras, velocity_scale, acceleration_scale, f"{p.id}.")))
    return out


def plan(problem=None, *, scene=None, tool=None, start=None, target=None, planner: str = "hybrid", checkpoint=None,
         seed: int = 0, **options) -> Trajectory:  # fmt: skip
    """Plan one problem: a :class:`~elmp.types.Problem`, or its parts — ``scene`` (a Scene or
    its dict), ``tool`` (a Tool, its dict, or None), ``start`` (7 joints) and ``target`` (a Pose,
    its dict, or a 4x4 TCP pose). See :func:`plan_many`."""
    from elmp.robot.description import use_robot

    robot = options.pop("robot", None)
    with use_robot(robot):  # (the parts, checked
        return plan_many([as_problem(problem, scene, tool, start, target)], planner, checkpoint, seed, **options)[0]


def as_problem(problem=None, scene=None, tool=None, start=None, target=None) -> Problem:
    """A Problem as :func:`plan` takes one: given, as its dict, or built from its parts."""
    if problem is None:
        if start is None or target is None:
            raise InputError("give a problem, or start and target (and a scene)", "problem")
        return make_problem(scene, tool, start, target)
    if isinstance(problem, Problem):
        return problem
    from elmp.types import OPTIONAL_PROBLEM_KEYS, PROBLEM_KEYS, warn_near_misses

    problem = Problem.from_dict(problem)
    warn_near_misses(problem.extras, PROBLEM_KEYS + OPTIONAL_PROBLEM_KEYS, "problem")
    return problem


def make_problem(scene, tool, start, target, pid: str = "problem") -> Problem:
    """A validated Problem from its parts (dicts are parsed as in problem files)."""
    import numpy as np

    from elmp.geometry.transforms import matrix_to_pose_np
    from elmp.tools.tool import Tool

    if isinstance(target, Pose):
        target = target.to_dict()
    elif not isinstance(target, dict):
        T = np.asarray(target, dtype=np.float64)
        if T.shape != (4, 4):
            raise InputError(f"expected a Pose, its dict or a 4x4 matrix, got shape {T.shape}", "target")
        pos, quat = matrix_to_pose_np(T)
        target = {"position": list(pos), "quaternion": list(quat)}
    scene = scene if scene is not None else Scene(())
    d = {"id": pid, "env": "custom", "scene": scene.to_dict() if isinstance(scene, Scene) else scene,
         "tool": tool.to_dict() if isinstance(tool, Tool) else tool,
         "start": [float(x) for x in np.asarray(start, dtype=np.float64).reshape(-1)], "target": target}  # fmt: skip
    from elmp.robot.description import default_robot

    return Problem.from_dict(d, robot=default_robot())
