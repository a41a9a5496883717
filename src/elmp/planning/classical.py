"""The classical planners behind the common interface (:class:`~elmp.planning.base.Planner`):
OMPL's RRTConnect / AIT* / BIT* (:class:`OMPLPlanner`, :mod:`elmp.planning.ompl`) and the
trajectory optimiser and MPC baselines (:class:`BaselinePlanner`, :mod:`elmp.planning.optimizer`,
:mod:`elmp.planning.mpc`), in this process or in warm spawn workers (:mod:`elmp.planning.workers`;
OMPL always in a worker: ``ompl==1.7.0`` crashes its process at interpreter exit, so it is never
imported in this one).

Near contact: a start or goal inside the planners' 1 cm sphere margin is planned from a pre-start
or to a pre-goal with a straight mesh-checked head or tail (:func:`departure`,
:func:`near_contact_plan`), at a smaller margin of :data:`MARGIN_LADDER` where nothing clears it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time

import numpy as np

from elmp.errors import InputError
from elmp.planning.base import (
    GLOBAL,
    REACTIVE,
    Planner,
    Progress,
    as_problems,
    check_workers,
    no_trajectory,
    problem_indices,
    task_seed,
)
from elmp.planning.workers import kept_pool
from elmp.types import Problem, Trajectory

#: per-problem budget (s) of the OMPL planners; AIT* and BIT* use all of it
OMPL_TIME_LIMITS = {"rrtconnect": 5.0, "aitstar": 5.0, "bitstar": 5.0}
OMPL_NAMES = tuple(OMPL_TIME_LIMITS)
BASELINE_NAMES = ("optimizer", "mpc")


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
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.robot.sphere_checker import SphereChecker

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
    (:func:`elmp.planning.approach.approach`). Failing both (or when the start is inside the
    margin), each margin of :data:`MARGIN_LADDER` below ``env_margin`` in turn. Nothing works:
    the problem unchanged at ``env_margin`` (the planner then says why)."""
    from elmp.planning.approach import approach
    from elmp.robot.description import default_robot
    from elmp.robot.sphere_checker import SphereChecker
    from elmp.robot.tables import robot_tables

    start = np.asarray(problem.start, dtype=np.float64)[None]
    goal = np.asarray(problem.goal_configuration, dtype=np.float64)[None]
    exempt = sphere_false_self_collisions(problem)
    for m in (env_margin, *(x for x in MARGIN_LADDER if x < env_margin)):
        checker = SphereChecker(problem.scene, problem.tool, env_margin=m, exempt_pairs=exempt)
        if not checker.valid_many(start)[0]:
            continue
        if checker.valid_many(goal)[0]:
            return problem, None, m, exempt
        app = approach(problem, problem.goal_configuration, robot_tables(default_robot()), env_margin=m,
                       exempt_pairs=exempt)  # fmt: skip
        if app is not None:
            return app[0], app[1], m, exempt
    return problem, None, env_margin, exempt


def departure(problem: Problem, env_margin: float, exempt=None) -> tuple[Problem, np.ndarray] | None:
    """A start the planners' sphere model refuses at every margin of the ladder, though the mesh
    checker finds it free (it sits nearer an obstacle — or a sparse cloud's point radius — than
    the conservative spheres allow): -> (the problem from a pre-start that clears ``env_margin``,
    the straight head from the start to it, mesh-checked), or None (the start is accepted at some
    margin, or no pre-start works). The pre-start is found as a goal's pre-goal is
    (:func:`elmp.planning.approach.approach`, the TCP backed off from the start's pose); the
    planner plans from it and the head is put in front of its path."""
    from elmp.planning.approach import approach
    from elmp.robot.compiled import fk_frames
    from elmp.robot.sphere_checker import SphereChecker
    from elmp.types import Pose

    q0 = np.asarray(problem.start, dtype=np.float64)
    if SphereChecker(problem.scene, problem.tool, env_margin=env_margin).valid_many(q0[None])[0]:
        return None  # (the common case: exemptions only ever accept more)
    exempt = sphere_false_self_collisions(problem) if exempt is None else exempt
    for m in (env_margin, *(x for x in MARGIN_LADDER if x < env_margin)):
        if SphereChecker(problem.scene, problem.tool, env_margin=m, exempt_pairs=exempt).valid_many(q0[None])[0]:
            return None
    from elmp.robot.model import robot_model  # (a start in contact: the IK's tensors)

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
    from elmp.robot.description import use_robot

    with use_robot(spec.get("robot", "panda")):
        _warm_up_on(spec, first)


def _warm_up_on(spec: dict, first: dict) -> None:
    if spec["kind"] == "baseline":
        BaselinePlanner(spec["name"], spec["cfg"]).warm_up(Problem.from_dict(first))
        return
    from elmp.planning.ompl import _ompl
    from elmp.robot.sphere_checker import SphereChecker

    p = Problem.from_dict(first)
    c = SphereChecker(p.scene, p.tool, env_margin=spec["planner"].env_margin)
    q = np.asarray(p.start, dtype=np.float64)
    c.valid(q)
    c.motion_valid(q, q + 1e-3)
    _ompl()


def _aitstar_fallback(spec: dict) -> dict:
    """A build of OMPL without AIT* gets BIT*, the closest anytime planner (and says so)."""
    cfg = spec["planner"]
    if cfg.planner != "aitstar":
        return spec
    from ompl import geometric as og

    if hasattr(og, "AITstar"):
        return spec
    return dict(spec, planner=dataclasses.replace(cfg, planner="bitstar"))


def _run_one(task, spec: dict) -> dict:
    """:func:`_plan_one` under the spec's robot (a worker's default robot is the Panda)."""
    from elmp.robot.description import use_robot

    with use_robot(spec.get("robot", "panda")):
        return _plan_one(task, spec)


def _plan_one(task, spec: dict) -> dict:
    """Plan one task ``(index, problem dict)``, or ``(index, problem dict, env margin, exempt self
    pairs)`` for an OMPL problem planned with a margin and exemptions of its own
    (:func:`near_contact_plan`; None: the planner's)."""
    index, problem_d, *rest = task
    if spec["kind"] == "ompl":
        from elmp.planning.ompl import plan_problem

        cfg = spec["planner"]
        margin = float(rest[0]) if rest and rest[0] is not None else cfg.env_margin
        exempt = tuple(map(tuple, rest[1])) if len(rest) > 1 and rest[1] else ()
        cfg = dataclasses.replace(cfg, env_margin=margin, rescue_margin=rescue_margin(margin), self_exempt=exempt)
        return {"index": index, **plan_problem(Problem.from_dict(problem_d), cfg, task_seed(spec["seed"], index))}

    problem = Problem.from_dict(problem_d)
    tr = baseline_plan(spec["name"])(problem, spec["cfg"], task_seed(spec["seed"], index))
    return {"index": index, "trajectory": tr.to_dict()}


def _warm_worker_main(tasks, results, spec: dict, first: dict | None) -> None:
    """A :class:`~elmp.planning.workers.WarmPool` worker: warm up once on ``spec`` / ``first``, then
    plan ``(token, (task, spec))`` items until None, each with its own spec; ``os._exit`` at the
    end (never the interpreter exit that ompl 1.7.0 crashes in)."""
    import sys

    import torch

    torch.set_num_threads(1)
    try:
        with contextlib.suppress(Exception):  # warm-up is an optimisation: the first task reports any real problem
            _warm_up(_aitstar_fallback(spec) if spec["kind"] == "ompl" else spec, first)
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


def run_in_workers(tasks: list[tuple[int, dict]], spec: dict, workers: int, progress: Progress | None = None) -> dict:
    """Run ``tasks`` [(index, problem dict)] on the process's warm pool of ``workers`` spawn
    processes (:func:`elmp.planning.workers.kept_pool`: started once, kept between calls) -> {index: result dict}.

    Raises RuntimeError when every worker died before all results came back."""
    out: dict = {}
    if not tasks:
        return out
    pool = kept_pool(_warm_worker_main, (spec, tasks[0][1]), workers)
    for res in pool.map([(t, spec) for t in tasks], "problems"):
        out[res["index"]] = res
        if progress is not None:
            progress(len(out))
    return out


# --------------------------------------------------------------------------- OMPL
class OMPLPlanner(Planner):
    """RRTConnect / AIT* / BIT* (:mod:`elmp.planning.ompl`) in spawn worker processes.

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
        from elmp.planning.ompl import PlannerConfig  # no ompl import: that happens in plan()

        if planner not in OMPL_NAMES:
            raise InputError(f"unknown OMPL planner {planner!r}; known: {list(OMPL_NAMES)}", "planner")
        limit = OMPL_TIME_LIMITS[planner] if time_limit is None else time_limit
        if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not np.isfinite(limit) or limit <= 0:
            raise InputError(f"must be a positive number of seconds, got {limit!r}", "time_limit")
        self.name = planner
        self.workers = check_workers(workers)
        self.cfg = PlannerConfig(planner=planner, time_limit=float(limit))

    def config(self) -> dict:
        d = dataclasses.asdict(self.cfg)
        d.update(name=self.name, workers=self.workers, goal="goal_configuration, else the nearest analytic IK",
                 margins=f"goal or start inside env_margin: {list(MARGIN_LADDER)}; no path: one rescue run at "
                 f"{rescue_margin(self.cfg.env_margin)} (RRTConnect)")  # fmt: skip
        return d

    def _with_goals(self, problems: list[Problem]) -> tuple[list[Problem], list[float], list[str]]:
        """Problems without a goal configuration get the nearest collision-free IK solution."""
        from elmp.robot.description import default_robot
        from elmp.robot.ik import collision_free_goals
        from elmp.robot.sphere_checker import SphereChecker
        from elmp.robot.tables import robot_tables

        out, extra_t, source = [], [], []
        for p in problems:
            if p.goal_configuration is not None:
                out.append(p)
                extra_t.append(0.0)
                source.append("problem")
                continue
            t0 = time.perf_counter()
            checker = SphereChecker(p.scene, p.tool, env_margin=self.cfg.env_margin)
            # (the robot's tables: the torch model is built only if the analytic IK finds nothing)
            model = robot_tables(default_robot())
            goals, _ = collision_free_goals(model, p.target.matrix, p.start, checker.valid_many)
            src = "ik"
            if not len(goals):  # near contact: a goal the mesh checker accepts (reached by approach())
                from elmp.planning.approach import mesh_valid_goals

                goals, src = mesh_valid_goals(p, model), "ik_mesh"
            if len(goals):
                p = dataclasses.replace(p, goal_configuration=tuple(float(x) for x in goals[0]))
            out.append(p)
            extra_t.append(time.perf_counter() - t0)
            source.append(src if len(goals) else "none")
        return out, extra_t, source

    def plan_many(self, problems, seed=0, workers=None, progress=None, indices=None) -> list[Trajectory]:
        problems = as_problems(problems)
        idx = problem_indices(indices, len(problems))
        workers = self.workers if workers is None else check_workers(workers)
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
        from elmp.robot.description import robot_ref

        spec = {"kind": "ompl", "planner": self.cfg, "seed": int(seed), "robot": robot_ref()}
        tasks = [(i, p.to_dict(), margins.get(k), exempts[k].tolist() if k in exempts else None)
                 for k, (i, p) in enumerate(zip(idx, with_goal))]  # fmt: skip
        res = run_in_workers(tasks, spec, workers, progress)
        out = []
        for k, (p, i, gt, gs) in enumerate(zip(problems, idx, goal_t, goal_src)):
            r = res[i]
            info = {"seed": task_seed(seed, i), "index": i, "goal_source": gs}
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
def baseline_plan(name: str):
    """The ``plan(problem, cfg, seed) -> Trajectory`` function of baseline ``name``: the trajectory
    optimiser (:func:`elmp.planning.optimizer.plan`) or the MPC (:func:`elmp.planning.mpc.plan`).
    Both never raise on a failed plan: ``extras["success"]`` and ``extras["reason"]`` report it."""
    if name == "optimizer":
        from elmp.planning.optimizer import plan
    elif name == "mpc":
        from elmp.planning.mpc import plan
    else:
        raise InputError(f"unknown baseline {name!r}; known: {list(BASELINE_NAMES)}", "planner")
    return plan


class BaselinePlanner(Planner):
    """The trajectory optimiser (``optimizer``, global) or the reactive MPC (``mpc``) of
    :mod:`elmp.planning.classical.baseline_plan`.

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
        from elmp.planning.mpc import MPCConfig
        from elmp.planning.optimizer import OptimizerConfig

        if name not in BASELINE_NAMES:
            raise InputError(f"unknown baseline {name!r}; known: {list(BASELINE_NAMES)}", "planner")
        self.name = name
        self.kind = GLOBAL if name == "optimizer" else REACTIVE
        self.workers = check_workers(workers)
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
        if self.name == "optimizer":
            cfg = dataclasses.replace(self.cfg, iterations=1, check_every=1)
        else:
            cfg = dataclasses.replace(self.cfg, max_steps=1)
        baseline_plan(self.name)(problem, cfg, 0)

    def _finish(self, p: Problem, tr: Trajectory, index: int, seed: int) -> Trajectory:
        extras = dict(tr.extras)
        q = np.asarray(tr.configurations, dtype=np.float64)
        # the optimiser reports failure with its lowest-cost seed, or the start alone
        planned = bool(extras.get("success")) or (self.kind == REACTIVE and len(q) > 1)
        extras.update(has_trajectory=planned, seed=seed, index=index)
        return dataclasses.replace(tr, configurations=q, planner=self.name, extras=extras)

    def plan_many(self, problems, seed=0, workers=None, progress=None, indices=None) -> list[Trajectory]:

        problems = as_problems(problems)
        idx = problem_indices(indices, len(problems))
        workers = self.workers if workers is None else check_workers(workers)
        seeds = [task_seed(seed, i) for i in idx]
        if workers == 1:
            if problems and not self._warm:
                self.warm_up(problems[0])
                self._warm = True
            out = []
            for k, (p, i, s) in enumerate(zip(problems, idx, seeds)):
                out.append(self._finish(p, baseline_plan(self.name)(p, self.cfg, s), i, s))
                if progress is not None:
                    progress(k + 1)
            return out
        from elmp.robot.description import robot_ref

        spec = {"kind": "baseline", "name": self.name, "cfg": self.cfg, "seed": int(seed), "robot": robot_ref()}
        res = run_in_workers([(i, p.to_dict()) for i, p in zip(idx, problems)], spec, workers, progress)
        out = []
        for p, i, s in zip(problems, idx, seeds):
            r = res[i]
            if "error" in r:
                out.append(no_trajectory(p, self.name, r["error"], 0.0, seed=s, index=i))
            else:
                out.append(self._finish(p, Trajectory.from_dict(r["trajectory"]), i, s))
        return out
