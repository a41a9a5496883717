"""Every planner behind one interface, so that ours and the baselines face the same problems.

:func:`get_planner` returns a :class:`Planner` whose :meth:`Planner.plan_many` turns a list of
problems into one :class:`~elmp.types.Trajectory` per problem, in order. Every trajectory carries
in ``extras``: ``success`` (the planner's own verdict: reached the target and, for the classical
planners, valid under their sphere model), ``reason`` (``"ok"`` or why not), ``has_trajectory``
(False when the planner produced no path; ``configurations`` is then the start alone, (1, dof)),
``seed`` and ``index`` (the problem's position in its file, which seeds it). ``planning_time_s``
is the solution time (query received → complete trajectory), ``first_action_time_s`` the
cold-start time (query received → first action).

Names:

- ``rrtconnect``, ``aitstar`` (OMPL 1.7's AIT*; ``bitstar`` when a build binds no AIT*) and
  ``bitstar``: :class:`OMPLPlanner`, the expert planners of :mod:`elmp.planning.ompl` (joint
  space, numba sphere checker with the tool, shortcut + spline post-processing to 50 waypoints)
  in spawn worker processes that end with ``os._exit`` (``ompl==1.7.0`` crashes the interpreter
  at exit, so it is never imported in this process). Budget: :data:`OMPL_TIME_LIMITS` — 5 s per
  problem for each (AIT* / BIT* are anytime and use all of it; RRTConnect stops at its first
  solution and takes the best of 2 runs, each capped at 5 s). They plan to the problem's
  ``goal_configuration``; a problem without one gets the collision-free analytic-IK solution
  nearest to the start (:func:`elmp.robot.ik.collision_free_goals`), its time counted
  in the solution time. Solution and cold-start time are both the worker's time for the problem
  (a global planner acts only once it is done); each worker warms up (numba cache, OMPL import)
  before its first problem.
- ``optimizer`` and ``mpc``: :class:`BaselinePlanner` over
  :data:`elmp.planning.classical.baseline_plan`, in this process (or in spawn workers with
  ``workers > 1``).
- a checkpoint path (``elmp.checkpoint/1``): :class:`PolicyPlanner`, closed-loop rollouts of the
  policy (:func:`elmp.policy.rollout.rollout`) until within 1 cm and 15° or the step cap (150).
  By default one problem at a time (``batch_size=1``), so that solution time = that problem's
  rollout wall time and cold-start time = query → first action, observation building (scene and
  target point sampling) included; ``batch_size > 1`` rolls batches out together for throughput
  (each problem then reports its batch's times). Without a name or checkpoint, the model shipped
  in the package (:mod:`elmp.checkpoints`).

Kinds: the classical *global* planners (``rrtconnect``, ``aitstar``, ``bitstar``,
``optimizer``) either return a plan or report failure — a failure is a run without a trajectory
(as robometrics counts them); *reactive* planners (``mpc``, policies) execute as they go, so
their path is always scored, reached or not (:attr:`Planner.kind`).

Seeds: problem ``index`` is planned with seed ``task_seed(seed, index)`` (the formula of
:func:`elmp.data.generate.plan_seed`), so ``elmp plan --index I`` and ``elmp evaluate`` plan a
problem identically.
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import numpy as np

from elmp.errors import InputError
from elmp.types import Problem, Trajectory

GLOBAL, REACTIVE = "global", "reactive"  # the planner kinds (Planner.kind)
Progress = Callable[[int], None]  # called with the number of problems finished so far


def task_seed(seed: int, index: int) -> int:
    """The planning seed of problem ``index`` under run seed ``seed`` (as
    :func:`elmp.data.generate.plan_seed`): an int in [0, 2³¹)."""
    return int(np.random.default_rng([int(seed), int(index)]).integers(2**31))


def as_problems(problems) -> list[Problem]:
    out = list(problems.problems if hasattr(problems, "problems") else problems)
    for i, p in enumerate(out):
        if not isinstance(p, Problem):
            raise InputError(f"expected a Problem, got {type(p).__name__}", f"problems[{i}]")
    return out


def problem_indices(indices, n: int) -> list[int]:
    if indices is None:
        return list(range(n))
    idx = [int(i) for i in indices]
    if len(idx) != n:
        raise InputError(f"expected {n} indices (one per problem), got {len(idx)}", "indices")
    return idx


def check_workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise InputError(f"expected an integer >= 1, got {workers!r}", "workers")
    return int(workers)


def no_trajectory(problem: Problem, planner: str, reason: str, time_s: float, **extras) -> Trajectory:
    """The trajectory record of a run that produced no path: the start alone, (1, dof)."""
    return Trajectory(
        problem_id=problem.id,
        configurations=np.asarray(problem.start, dtype=np.float64)[None],
        planner=planner,
        planning_time_s=time_s,
        first_action_time_s=time_s,
        extras={"success": False, "reason": reason, "has_trajectory": False, **extras},
    )


class Planner(abc.ABC):
    """A planner under the common interface; see the module docstring.

    Attributes
    ----------
    name : str
        Recorded in trajectories and metrics (``"rrtconnect"``, ``"elmp-apg"``, …).
    kind : str
        ``"global"`` (a reported failure is a run without a trajectory) or ``"reactive"``
        (the executed path is always scored).
    """

    name: str = ""
    kind: str = GLOBAL

    @abc.abstractmethod
    def config(self) -> dict:
        """The planner's settings as plain JSON values (stored in the metrics file)."""

    @abc.abstractmethod
    def plan_many(
        self, problems, seed: int = 0, workers: int | None = None, progress: Progress | None = None, indices=None
    ) -> list[Trajectory]:
        """Plan every problem; one :class:`Trajectory` per problem, in order.

        Parameters
        ----------
        problems : sequence of Problem (or a ProblemSet)
        seed : int
            Run seed; problem i is planned with ``task_seed(seed, indices[i])``.
        workers : int, optional
            Worker processes (classical planners; policies batch instead). None: the planner's own.
        progress : callable, optional
            Called with the number of problems done after each one.
        indices : sequence of int, optional
            The problems' positions in their file (default 0 … n−1), for the seeds.

        Returns
        -------
        list of Trajectory
            ``configurations`` (T_i, dof) float64; ``extras`` as in the module docstring.
        """
