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
  ``bitstar``: :class:`OMPLPlanner`, the expert planners of :mod:`elmp.experts.planners` (joint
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
  :data:`elmp.evaluation.baselines.PLANNERS`, in this process (or in spawn workers with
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
import dataclasses
import os
import time
from collections.abc import Callable

import numpy as np

from elmp.errors import InputError
from elmp.policy.config import ClearanceConfig, HomingConfig
from elmp.protocol import DT, MAX_STEPS, ORIENTATION_TOLERANCE_DEG, POSITION_TOLERANCE_M
from elmp.types import Problem, Trajectory

#: per-problem budget (s) of the OMPL planners; AIT* and BIT* use all of it
OMPL_TIME_LIMITS = {"rrtconnect": 5.0, "aitstar": 5.0, "bitstar": 5.0}
OMPL_NAMES = tuple(OMPL_TIME_LIMITS)
BASELINE_NAMES = ("optimizer", "mpc")
GLOBAL, REACTIVE = "global", "reactive"

Progress = Callable[[int], None]  # called with the number of problems finished so far


def task_seed(seed: int, index: int) -> int:
    """The planning seed of problem ``index`` under run seed ``seed`` (as
    :func:`elmp.data.generate.plan_seed`): an int in [0, 2³¹)."""
    return int(np.random.default_rng([int(seed), int(index)]).integers(2**31))


def _as_problems(problems) -> list[Problem]:
    out = list(problems.problems if hasattr(problems, "problems") else problems)
    for i, p in enumerate(out):
        if not isinstance(p, Problem):
            raise InputError(f"expected a Problem, got {type(p).__name__}", f"problems[{i}]")
    return out


def _indices(indices, n: int) -> list[int]:
    if indices is None:
        return list(range(n))
    idx = [int(i) for i in indices]
    if len(idx) != n:
        raise InputError(f"expected {n} indices (one per problem), got {len(idx)}", "indices")
    return idx


def _check_workers(workers) -> int:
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


#: planning margins tried, in order, for a problem whose start or goal is inside the planner's own
#: (1 cm) and has no pre-goal clear of it: the sphere model covers the meshes, so a path valid at
#: a smaller margin is still collision-free at its states, and every path is mesh-checked after
MARGIN_LADDER = (0.005, 0.002, 0.0)


def rescue_margin(env_margin: float) -> float | None:
    """The margin of RRTConnect's rescue run for a problem planned at ``env_margin`` (its first
    run found no path): the smallest positive margin of :data:`MARGIN_LADDER` below it, else 0;
    None at 0."""
    below = [m for m in MARGIN_LADDER if m < env_margin]
    if not below:
        return None
    positive = [m for m in below if m > 0]
    return min(positive) if positive else 0.0


def sphere_false_self_collisions(problem: Problem, robot=None) -> np.ndarray:
    """Self pairs (K, 2, model sphere indices) the sphere model finds in collision at the start
    or the goal configuration where the mesh checker finds that configuration free of self
    collision: the conservative spheres of a large tool overlap the forearm's in a pose the meshes
    allow. Left out of the planning checks (``PlannerConfig.self_exempt``), they let such a
    problem be planned; its path is still mesh-checked."""
    from elmp.experts.checker import SphereChecker
    from elmp.robot.mesh_checker import mesh_checker

    checker = SphereChecker(problem.scene, problem.tool, robot=robot)
    mesh = None
    out = []
    for q in (problem.start, problem.goal_configuration):
        if q is None:
            continue
        bad = checker.self_violations(q)
        if not len(bad):
            continue
        mesh = mesh or mesh_checker(robot)
        if not mesh.check(np.asarray(q, dtype=np.float64), problem.scene, problem.tool).self:
            out.append(bad)
    return np.unique(np.concatenate(out), axis=0) if out else np.zeros((0, 2), np.int64)


def near_contact_plan(problem: Problem, env_margin: float) -> tuple[Problem, np.ndarray | None, float, np.ndarray]:
    """How to plan ``problem`` (with a goal configuration) when its start or goal is near contact:
    -> (the problem to plan, the straight tail to append or None, the planning margin, the self
    pairs to leave out of the planning checks).

    The self pairs are :func:`sphere_false_self_collisions` (usually none). At ``env_margin``
    first: the problem as it is when its goal clears it, else a pre-goal and tail
    (:func:`elmp.evaluation.approach.approach`). Failing both (or when the start is inside the
    margin), each margin of :data:`MARGIN_LADDER` below ``env_margin`` in turn. Nothing works:
    the problem unchanged at ``env_margin`` (the planner then says why)."""
    from elmp.evaluation.approach import approach
    from elmp.experts.checker import SphereChecker
    from elmp.robot.model import robot_model

    start = np.asarray(problem.start, dtype=np.float64)[None]
    goal = np.asarray(problem.goal_configuration, dtype=np.float64)[None]
    exempt = sphere_false_self_collisions(problem)
    for m in (env_margin, *(x for x in MARGIN_LADDER if x < env_margin)):
        checker = SphereChecker(problem.scene, problem.tool, env_margin=m, exempt_pairs=exempt)
        if not checker.valid_many(start)[0]:
            continue
        if checker.valid_many(goal)[0]:
            return problem, None, m, exempt
        app = approach(problem, problem.goal_configuration, robot_model(), env_margin=m, exempt_pairs=exempt)
        if app is not None:
            return app[0], app[1], m, exempt
    return problem, None, env_margin, exempt


def departure(problem: Problem, env_margin: float, exempt=None) -> tuple[Problem, np.ndarray] | None:
    """A start the planners' sphere model refuses at every margin of the ladder, though the mesh
    checker finds it free (it sits nearer an obstacle — or a sparse cloud's point radius — than
    the conservative spheres allow): -> (the problem from a pre-start that clears ``env_margin``,
    the straight head from the start to it, mesh-checked), or None (the start is accepted at some
    margin, or no pre-start works). The pre-start is found as a goal's pre-goal is
    (:func:`elmp.evaluation.approach.approach`, the TCP backed off from the start's pose); the
    planner plans from it and the head is put in front of its path."""
    from elmp.evaluation.approach import approach
    from elmp.experts.checker import SphereChecker
    from elmp.robot.compiled import fk_frames
    from elmp.robot.model import robot_model
    from elmp.types import Pose

    q0 = np.asarray(problem.start, dtype=np.float64)
    if SphereChecker(problem.scene, problem.tool, env_margin=env_margin).valid_many(q0[None])[0]:
        return None  # (the common case: exemptions only ever accept more)
    exempt = sphere_false_self_collisions(problem) if exempt is None else exempt
    for m in (env_margin, *(x for x in MARGIN_LADDER if x < env_margin)):
        if SphereChecker(problem.scene, problem.tool, env_margin=m, exempt_pairs=exempt).valid_many(q0[None])[0]:
            return None
    model = robot_model()
    T0 = fk_frames(model.robot, q0[None])[0][model.robot.frame_index(model.robot.tcp)]
    mirrored = dataclasses.replace(problem, target=Pose.from_matrix(T0), goal_configuration=tuple(q0))
    for m in (env_margin, *(x for x in MARGIN_LADDER if x < env_margin)):
        app = approach(mirrored, q0, model, env_margin=m, exempt_pairs=exempt)
        if app is not None:
            sub, tail = app  # tail: the pre-start's neighbour ... the start
            return dataclasses.replace(problem, start=tuple(sub.goal_configuration)), tail[::-1]
    return None


# --------------------------------------------------------------------------- worker processes
def _warm_up(spec: dict, first: dict | None) -> None:
    """Load what a first problem would otherwise pay for (numba cache, OMPL, torch kernels)."""
    if first is None:
        return
    if spec["kind"] == "baseline":
        BaselinePlanner(spec["name"], spec["cfg"]).warm_up(Problem.from_dict(first))
        return
    from elmp.experts.checker import SphereChecker
    from elmp.experts.planners import _ompl

    p = Problem.from_dict(first)
    c = SphereChecker(p.scene, p.tool, env_margin=spec["generate"].planner.env_margin)
    q = np.asarray(p.start, dtype=np.float64)
    c.valid(q)
    c.motion_valid(q, q + 1e-3)
    _ompl()


def _aitstar_fallback(spec: dict) -> dict:
    """A build of OMPL without AIT* gets BIT*, the closest anytime planner (and says so)."""
    gen = spec["generate"]
    if gen.planner.planner != "aitstar":
        return spec
    from ompl import geometric as og

    if hasattr(og, "AITstar"):
        return spec
    planner = dataclasses.replace(gen.planner, planner="bitstar")
    return dict(spec, generate=dataclasses.replace(gen, planner=planner))


def _run_one(task, spec: dict) -> dict:
    """Plan one task ``(index, problem dict)``, or ``(index, problem dict, env margin, exempt self
    pairs)`` for an OMPL problem planned with a margin and exemptions of its own
    (:func:`near_contact_plan`; None: the planner's)."""
    index, problem_d, *rest = task
    if spec["kind"] == "ompl":
        from elmp.data.generate import run_task

        gen = spec["generate"]
        margin = float(rest[0]) if rest and rest[0] is not None else gen.planner.env_margin
        exempt = tuple(map(tuple, rest[1])) if len(rest) > 1 and rest[1] else ()
        planner = dataclasses.replace(gen.planner, env_margin=margin, rescue_margin=rescue_margin(margin),
                                      self_exempt=exempt)  # fmt: skip
        r = run_task((index, "problem", problem_d), dataclasses.replace(gen, planner=planner))
        r.pop("problem_json", None)
        return r
    from elmp.evaluation.baselines import PLANNERS

    problem = Problem.from_dict(problem_d)
    tr = PLANNERS[spec["name"]](problem, spec["cfg"], task_seed(spec["seed"], index))
    return {"index": index, "trajectory": tr.to_dict()}


def _warm_worker_main(tasks, results, spec: dict, first: dict | None) -> None:
    """A :class:`~elmp.experts.pool.WarmPool` worker: warm up once on ``spec`` / ``first``, then
    plan ``(token, (task, spec))`` items until None, each with its own spec; ``os._exit`` at the
    end (never the interpreter exit that ompl 1.7.0 crashes in)."""
    import sys

    import torch

    torch.set_num_threads(1)
    try:
        try:
            _warm_up(_aitstar_fallback(spec) if spec["kind"] == "ompl" else spec, first)
        except Exception:  # warm-up is an optimisation: the first task reports any real problem
            pass
        while True:
            item = tasks.get()
            if item is None:
                break
            token, (task, task_spec) = item
            try:
                if task_spec["kind"] == "ompl":
                    task_spec = _aitstar_fallback(task_spec)
                res = _run_one(task, task_spec)
            except Exception as e:  # a bad task must not take the pool down
                res = {"index": task[0], "error": f"error:{type(e).__name__}:{e}"[:200]}
            results.put((token, res))
    finally:
        results.close()
        results.join_thread()  # the queue's feeder thread must hand every result over first
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)


_POOLS: dict[int, object] = {}  # workers -> the process's WarmPool of that size


def _close_pools() -> None:
    for pool in _POOLS.values():
        pool.close(timeout=2.0)
    _POOLS.clear()


def warm_pool(workers: int, spec: dict, first: dict | None):
    """The process's :class:`~elmp.experts.pool.WarmPool` of ``workers`` planner workers (started,
    warmed on ``spec`` / ``first``, on first use; replaced when a worker has died)."""
    import atexit

    from elmp.experts.pool import WarmPool

    pool = _POOLS.get(workers)
    if pool is not None and pool.alive():
        return pool
    if pool is not None:
        pool.close(timeout=1.0)
    if not _POOLS:
        atexit.register(_close_pools)
    pool = _POOLS[workers] = WarmPool(_warm_worker_main, (spec, first), workers)
    return pool


def run_in_workers(tasks: list[tuple[int, dict]], spec: dict, workers: int, progress: Progress | None = None) -> dict:
    """Run ``tasks`` [(index, problem dict)] on the process's warm pool of ``workers`` spawn
    processes (:func:`warm_pool`: started once, kept between calls) -> {index: result dict}.

    Raises RuntimeError when every worker died before all results came back."""
    out: dict = {}
    if not tasks:
        return out
    pool = warm_pool(workers, spec, tasks[0][1])
    for res in pool.map([(t, spec) for t in tasks], "problems"):
        out[res["index"]] = res
        if progress is not None:
            progress(len(out))
    return out


def policy_statics(builder, p: Problem, seed: int):
    """The problem's observation statics from its own seed (so batching does not change them) ->
    (Statics or None, the reason it cannot be rolled out, or None): a start that collides (mesh
    checker) is ``start_invalid``; a goal-configuration network whose target has no
    collision-free IK solution is ``unreachable_target``. Neither stops a batch."""
    from elmp.evaluation.collision import check_configurations

    env, slf, _ = check_configurations(p, np.asarray(p.start, dtype=np.float64)[None])
    if env[0] or slf[0]:
        return None, "start_invalid"
    try:
        return builder.statics(p, np.random.default_rng(seed)), None
    except InputError as e:
        if e.field != "target":
            raise
        return None, "unreachable_target"


# --------------------------------------------------------------------------- OMPL
class OMPLPlanner(Planner):
    """RRTConnect / AIT* / BIT* (:mod:`elmp.experts.planners`) in spawn worker processes.

    Parameters
    ----------
    planner : str
        ``"rrtconnect"``, ``"aitstar"`` or ``"bitstar"``.
    time_limit : float, optional
        Budget per problem (s); default :data:`OMPL_TIME_LIMITS`.
    workers : int
        Worker processes (default 1: per-problem times are not shared with other planning).
    """

    kind = GLOBAL

    def __init__(self, planner: str = "rrtconnect", time_limit: float | None = None, workers: int = 1):
        from elmp.experts.planners import PlannerConfig  # no ompl import: that happens in plan()

        if planner not in OMPL_NAMES:
            raise InputError(f"unknown OMPL planner {planner!r}; known: {list(OMPL_NAMES)}", "planner")
        limit = OMPL_TIME_LIMITS[planner] if time_limit is None else time_limit
        if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not np.isfinite(limit) or limit <= 0:
            raise InputError(f"must be a positive number of seconds, got {limit!r}", "time_limit")
        self.name = planner
        self.workers = _check_workers(workers)
        self.cfg = PlannerConfig(planner=planner, time_limit=float(limit))

    def config(self) -> dict:
        d = dataclasses.asdict(self.cfg)
        d.update(name=self.name, workers=self.workers, goal="goal_configuration, else the nearest analytic IK",
                 margins=f"goal or start inside env_margin: {list(MARGIN_LADDER)}; no path: one rescue run at "
                 f"{rescue_margin(self.cfg.env_margin)} (RRTConnect)")  # fmt: skip
        return d

    def _with_goals(self, problems: list[Problem]) -> tuple[list[Problem], list[float], list[str]]:
        """Problems without a goal configuration get the nearest collision-free IK solution."""
        from elmp.experts.checker import SphereChecker
        from elmp.robot.ik import collision_free_goals
        from elmp.robot.model import robot_model

        out, extra_t, source = [], [], []
        for p in problems:
            if p.goal_configuration is not None:
                out.append(p)
                extra_t.append(0.0)
                source.append("problem")
                continue
            t0 = time.perf_counter()
            checker = SphereChecker(p.scene, p.tool, env_margin=self.cfg.env_margin)
            goals, _ = collision_free_goals(robot_model(), p.target.matrix, p.start, checker.valid_many)
            src = "ik"
            if not len(goals):  # near contact: a goal the mesh checker accepts (reached by approach())
                from elmp.evaluation.approach import mesh_valid_goals

                goals, src = mesh_valid_goals(p, robot_model()), "ik_mesh"
            if len(goals):
                p = dataclasses.replace(p, goal_configuration=tuple(float(x) for x in goals[0]))
            out.append(p)
            extra_t.append(time.perf_counter() - t0)
            source.append(src if len(goals) else "none")
        return out, extra_t, source

    def plan_many(self, problems, seed=0, workers=None, progress=None, indices=None) -> list[Trajectory]:
        from elmp.data.generate import GenerateConfig, plan_seed

        problems = _as_problems(problems)
        idx = _indices(indices, len(problems))
        workers = self.workers if workers is None else _check_workers(workers)
        with_goal, goal_t, goal_src = self._with_goals(problems)
        # goals inside the margin (near contact): plan to a pre-goal, then a straight tail to the
        # goal; where no pre-goal clears the margin, a smaller one (MARGIN_LADDER) for this problem
        tails, margins, exempts, heads = {}, {}, {}, {}
        for k, p in enumerate(with_goal):
            if p.goal_configuration is not None:
                t0 = time.perf_counter()
                dep = departure(p, self.cfg.env_margin)  # a start inside every margin: plan from a pre-start
                if dep is not None:
                    p, heads[k] = dep
                with_goal[k], tail, margin, exempt = near_contact_plan(p, self.cfg.env_margin)
                if tail is not None:
                    tails[k] = tail
                if margin != self.cfg.env_margin:
                    margins[k] = margin
                if len(exempt):
                    exempts[k] = exempt
                goal_t[k] += time.perf_counter() - t0
        gen = GenerateConfig(planner=self.cfg, workers=workers, seed=int(seed))
        spec = {"kind": "ompl", "generate": gen}
        tasks = [(i, p.to_dict(), margins.get(k), exempts[k].tolist() if k in exempts else None)
                 for k, (i, p) in enumerate(zip(idx, with_goal))]  # fmt: skip
        res = run_in_workers(tasks, spec, workers, progress)
        out = []
        for k, (p, i, gt, gs) in enumerate(zip(problems, idx, goal_t, goal_src)):
            r = res[i]
            info = {"seed": plan_seed(gen, i), "index": i, "goal_source": gs}
            if k in tails:
                info["approach"] = True
            if k in heads:
                info["departure"] = True
            if k in margins:
                info["planning_env_margin"] = margins[k]
            if k in exempts:
                info["sphere_self_pairs_exempt"] = len(exempts[k])
            if "error" in r:
                out.append(no_trajectory(p, self.name, r["error"], gt, **info))
                continue
            t = float(r["total_time_s"]) + gt
            info.update(ompl_planner=r["planner"], ompl_plan_time_s=float(r["plan_time_s"]))
            if r.get("env_margin") is not None and r["env_margin"] != margins.get(k, self.cfg.env_margin):
                info["planning_env_margin"] = r["env_margin"]  # the rescue run's
                info["rescue"] = True
            if not r["success"]:
                out.append(no_trajectory(p, self.name, r["reason"], t, **info))
                continue
            q = np.asarray(r["trajectory"], dtype=np.float64)
            if k in tails:
                q = np.concatenate([q, tails[k]])
            if k in heads:
                q = np.concatenate([heads[k], q])
            out.append(
                Trajectory(
                    problem_id=p.id,
                    configurations=q,
                    dt=float(r["dt"]),
                    planner=self.name,
                    planning_time_s=t,
                    first_action_time_s=t,
                    extras={"success": True, "reason": "ok", "has_trajectory": True, **info},
                )
            )
        return out


# --------------------------------------------------------------------------- optimizer / mpc
class BaselinePlanner(Planner):
    """The trajectory optimiser (``optimizer``, global) or the reactive MPC (``mpc``) of
    :mod:`elmp.evaluation.baselines`.

    Parameters
    ----------
    name : str
        ``"optimizer"`` or ``"mpc"``.
    cfg : OptimizerConfig or MPCConfig, optional
        Default: the module's defaults (``time_limit`` sets the optimiser's ``time_budget_s``).
    workers : int
        1 (default): plan in this process; more: spawn worker processes.
    """

    def __init__(self, name: str, cfg=None, workers: int = 1, time_limit: float | None = None):
        from elmp.evaluation.baselines.mpc import MPCConfig
        from elmp.evaluation.baselines.optimizer import OptimizerConfig

        if name not in BASELINE_NAMES:
            raise InputError(f"unknown baseline {name!r}; known: {list(BASELINE_NAMES)}", "planner")
        self.name = name
        self.kind = GLOBAL if name == "optimizer" else REACTIVE
        self.workers = _check_workers(workers)
        if cfg is None:
            cfg = OptimizerConfig() if name == "optimizer" else MPCConfig()
        if time_limit is not None:
            if name != "optimizer":
                raise InputError("only the optimizer and the OMPL planners have a time budget", "time_limit")
            if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) or not time_limit > 0:
                raise InputError(f"must be a positive number of seconds, got {time_limit!r}", "time_limit")
            cfg = dataclasses.replace(cfg, time_budget_s=float(time_limit))
        self.cfg = cfg
        self._warm = False

    def config(self) -> dict:
        d = {
            k: (str(v) if not isinstance(v, (int, float, str, bool, type(None))) else v)
            for k, v in dataclasses.asdict(self.cfg).items()
        }
        d.update(name=self.name, workers=self.workers)
        return d

    def warm_up(self, problem: Problem) -> None:
        """One cheap plan of ``problem`` (one iteration / one step) before anything is timed, so
        the first timed query does not pay for one-off costs (numba cache, torch kernels)."""
        from elmp.evaluation.baselines import PLANNERS

        if self.name == "optimizer":
            cfg = dataclasses.replace(self.cfg, iterations=1, check_every=1)
        else:
            cfg = dataclasses.replace(self.cfg, max_steps=1)
        PLANNERS[self.name](problem, cfg, 0)

    def _finish(self, p: Problem, tr: Trajectory, index: int, seed: int) -> Trajectory:
        extras = dict(tr.extras)
        q = np.asarray(tr.configurations, dtype=np.float64)
        # the optimiser reports failure with its lowest-cost seed, or the start alone
        planned = bool(extras.get("success")) or (self.kind == REACTIVE and len(q) > 1)
        extras.update(has_trajectory=planned, seed=seed, index=index)
        return dataclasses.replace(tr, configurations=q, planner=self.name, extras=extras)

    def plan_many(self, problems, seed=0, workers=None, progress=None, indices=None) -> list[Trajectory]:
        from elmp.evaluation.baselines import PLANNERS
        from elmp.viz.scene_data import trajectory_from_dict

        problems = _as_problems(problems)
        idx = _indices(indices, len(problems))
        workers = self.workers if workers is None else _check_workers(workers)
        seeds = [task_seed(seed, i) for i in idx]
        if workers == 1:
            if problems and not self._warm:
                self.warm_up(problems[0])
                self._warm = True
            out = []
            for k, (p, i, s) in enumerate(zip(problems, idx, seeds)):
                out.append(self._finish(p, PLANNERS[self.name](p, self.cfg, s), i, s))
                if progress is not None:
                    progress(k + 1)
            return out
        spec = {"kind": "baseline", "name": self.name, "cfg": self.cfg, "seed": int(seed)}
        res = run_in_workers([(i, p.to_dict()) for i, p in zip(idx, problems)], spec, workers, progress)
        out = []
        for p, i, s in zip(problems, idx, seeds):
            r = res[i]
            if "error" in r:
                out.append(no_trajectory(p, self.name, r["error"], 0.0, seed=s, index=i))
            else:
                out.append(self._finish(p, trajectory_from_dict(r["trajectory"]), i, s))
        return out


# --------------------------------------------------------------------------- learned policies
#: the learned planners' clearance projection unless told otherwise (elmp.policy.clearance)
DEFAULT_CLEARANCE = ClearanceConfig()
#: and their final approach to the goal configuration (elmp.policy.config.HomingConfig)
DEFAULT_HOMING = HomingConfig()


class PolicyPlanner(Planner):
    """A learned policy (any checkpoint kind: elmp, mpinets, bbox) rolled out in closed loop.

    Parameters
    ----------
    checkpoint : str or dict
        A checkpoint file (``elmp.checkpoint/1``) or its loaded dict.
    batch_size : int
        1 (default): one problem at a time, honest per-problem times. More: batched rollouts.
    max_steps : int
        Step cap (150, MπNets).
    pos_tol, rot_tol_deg : float
        Stop once within these of the target (1 cm, 15°).
    device : str
        Torch device of the policy.
    threads : int, optional
        Torch intra-op threads while planning (restored afterwards); None leaves torch's setting.
    warmup : bool
        Roll the first problem out for a couple of steps before timing anything, so the first
        timed query does not pay for one-off allocations.
    dt : float
        Time step of the rollout's waypoints (0.08 s, the protocol's).
    name : str, optional
        Default ``"{network kind}-{stage}"`` from the checkpoint, e.g. ``"elmp-apg"``, with
        ``"+clearance"`` when the projection is on.
    clearance : ClearanceConfig or None
        After each step, project the configuration away from the observed scene cloud
        (:mod:`elmp.policy.clearance`; default: its default settings); None or 0 iterations: the
        network alone.
    homing : HomingConfig or None
        Near the target, step straight to the goal configuration (default: its default settings;
        goal-configuration networks); None or radius 0: the network to the end.
    """

    kind = REACTIVE

    def __init__(
        self,
        checkpoint,
        batch_size: int = 1,
        max_steps: int = MAX_STEPS,
        pos_tol: float = POSITION_TOLERANCE_M,
        rot_tol_deg: float = ORIENTATION_TOLERANCE_DEG,
        device: str = "cpu",
        threads: int | None = None,
        warmup: bool = True,
        dt: float = DT,
        name: str | None = None,
        clearance=DEFAULT_CLEARANCE,
        homing=DEFAULT_HOMING,
    ):
        from elmp.policy.checkpoint import load_checkpoint, policy_from_checkpoint

        for key, v in (("batch_size", batch_size), ("max_steps", max_steps)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"expected an integer >= 1, got {v!r}", key)
        if threads is not None:
            _check_workers(threads)
        self.path = checkpoint if isinstance(checkpoint, str) else None
        ck = load_checkpoint(checkpoint, map_location=device) if isinstance(checkpoint, str) else checkpoint
        try:
            self.net, self.builder = policy_from_checkpoint(ck, device=device)
        except (KeyError, TypeError, RuntimeError) as e:
            raise InputError(f"cannot restore a policy from it ({type(e).__name__}: {e})", "checkpoint") from e
        net_kind = ck.get("network", {}).get("kind", "elmp")
        if clearance is not None and not isinstance(clearance, ClearanceConfig):
            raise InputError(f"expected a ClearanceConfig or None, got {type(clearance).__name__}", "clearance")
        self.clearance = clearance if clearance is not None and clearance.active else None
        if homing is not None and not isinstance(homing, HomingConfig):
            raise InputError(f"expected a HomingConfig or None, got {type(homing).__name__}", "homing")
        if homing is not None and homing.active and not self.builder.goal_q and homing is not DEFAULT_HOMING:
            import logging

            logging.getLogger("elmp.evaluation").warning(
                "homing needs a goal-configuration network; %s has none, so its rollouts do not home", net_kind)
        self.homing = homing if homing is not None and homing.active and self.builder.goal_q else None
        self.name = name or f"{net_kind}-{ck.get('stage', 'policy')}" + ("+clearance" if self.clearance else "") + (
            "+homing" if self.homing else "")  # fmt: skip
        self.info = {
            "checkpoint": self.path,
            "stage": ck.get("stage"),
            "step": ck.get("step"),
            "preset": ck.get("preset"),
            "network_kind": net_kind,
        }
        self.batch_size, self.max_steps = int(batch_size), int(max_steps)
        self.pos_tol, self.rot_tol_deg, self.dt = float(pos_tol), float(rot_tol_deg), float(dt)
        self.device, self.threads, self.warmup = device, threads, bool(warmup)
        self._warm = False

    def config(self) -> dict:
        return {
            **self.info,
            "name": self.name,
            "batch_size": self.batch_size,
            "max_steps": self.max_steps,
            "pos_tol": self.pos_tol,
            "rot_tol_deg": self.rot_tol_deg,
            "device": self.device,
            "threads": self.threads,
            "dt": self.dt,
            "clearance": None if self.clearance is None else self.clearance.to_dict(),
            "homing": None if self.homing is None else self.homing.to_dict(),
        }

    def _statics(self, p: Problem, seed: int):
        return policy_statics(self.builder, p, seed)

    def plan_many(self, problems, seed=0, workers=None, progress=None, indices=None) -> list[Trajectory]:
        from elmp.policy.observation import stack_statics
        from elmp.policy.rollout import rollout
        from elmp.runtime import torch_threads

        problems = _as_problems(problems)
        idx = _indices(indices, len(problems))
        seeds = [task_seed(seed, i) for i in idx]
        out: list[Trajectory] = []
        with torch_threads(self.threads):
            if self.warmup and not self._warm and problems:
                rollout(self.net, self.builder, problems[:1], max_steps=2, seed=0)
                self._warm = True
            for b0 in range(0, len(problems), self.batch_size):
                batch, bseeds = problems[b0 : b0 + self.batch_size], seeds[b0 : b0 + self.batch_size]
                t0 = time.perf_counter()
                prepared = [self._statics(p, s) for p, s in zip(batch, bseeds)]
                live = [k for k, (st, _) in enumerate(prepared) if st is not None]
                t_st = time.perf_counter() - t0
                r = None
                if live:
                    statics = stack_statics([prepared[k][0] for k in live], device=self.builder.model.device)
                    r = rollout(self.net, self.builder, [batch[k] for k in live], self.max_steps, self.pos_tol,
                                self.rot_tol_deg, statics=statics, clearance=self.clearance,
                                clearance_seeds=[bseeds[k] for k in live], homing=self.homing)  # fmt: skip
                solution = t_st + (r.total_time_s if r else 0.0)
                cold = t_st + (r.first_action_time_s if r else 0.0)
                for k, p in enumerate(batch):
                    info = {"batch_size": len(batch), "seed": bseeds[k], "index": idx[b0 + k]}
                    if k not in live:
                        out.append(no_trajectory(p, self.name, prepared[k][1], solution, **info))
                        continue
                    i = live.index(k)
                    q = np.asarray(r.configurations[i], dtype=np.float64)
                    reached = bool(r.reached[i])
                    out.append(
                        Trajectory(
                            problem_id=p.id, configurations=q, dt=self.dt, planner=self.name,
                            planning_time_s=solution, first_action_time_s=cold,
                            extras={
                                "success": reached, "reason": "ok" if reached else "step_cap",
                                "has_trajectory": True, "steps": len(q) - 1,
                                "position_error": float(r.position_error[i]),
                                "rotation_error_deg": float(r.rotation_error_deg[i]), **info,
                            },
                        )
                    )  # fmt: skip
                if progress is not None:
                    progress(len(out))
        return out


__all__ = [
    "BASELINE_NAMES",
    "OMPL_NAMES",
    "OMPL_TIME_LIMITS",
    "BaselinePlanner",
    "OMPLPlanner",
    "Planner",
    "PolicyPlanner",
    "no_trajectory",
    "run_in_workers",
    "MARGIN_LADDER",
    "departure",
    "near_contact_plan",
    "sphere_false_self_collisions",
    "task_seed",
]
