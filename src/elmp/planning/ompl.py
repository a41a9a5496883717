"""OMPL's RRTConnect, BIT* and AIT* in joint space on the numba sphere checker (the expert planners).

``ompl==1.7.0`` is the release that binds AIT*; its processes crash at interpreter exit, so
this module is only imported inside worker processes that end with ``os._exit`` after flushing
(:mod:`elmp.planning.workers`). Never import it in a long-lived main process or a test process.

Determinism: states are drawn by our own state sampler from a numpy RNG seeded per problem, so
RRTConnect (which stops at its first solution) returns the same path for the same seed in any
process. The anytime planners (BIT*, AIT*) stop on a time budget and are not reproducible.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from elmp.planning.postprocess import PostprocessConfig, RejectedPath, postprocess

PLANNERS = ("rrtconnect", "bitstar", "aitstar")


@dataclass(frozen=True)
class PlannerConfig:
    planner: str = "rrtconnect"
    time_limit: float = 2.0  # s; the anytime planners use all of it
    env_margin: float = 0.01
    range: float = 0.0  # RRTConnect step (rad); 0 = OMPL's default
    restarts: int = 2  # RRTConnect: best of this many runs (each shortcut restart_shortcut_iters times)
    restart_shortcut_iters: int = 30
    # RRTConnect: when the first run finds no path, its restart budget goes to one rescue run at
    # this smaller margin instead (a narrow passage at env_margin is wider there; the sphere
    # model covers the meshes, so states at margin 0 are still collision-free). None: no rescue
    rescue_margin: float | None = None
    # self pairs (model sphere indices) left out of the checks: the sphere model's false self
    # collisions at a mesh-free start or goal (elmp.planning.classical.near_contact_plan)
    self_exempt: tuple = ()
    postprocess: PostprocessConfig = PostprocessConfig()


@dataclass
class OMPLResult:
    problem_id: str
    success: bool
    reason: str  # "ok" or why it was rejected
    trajectory: np.ndarray | None
    dt: float
    planner: str
    plan_time_s: float
    total_time_s: float
    raw_length: float
    length: float
    seed: int
    env_margin: float | None = None  # the margin the path was planned at (cfg's, or the rescue's)


def path_length(path) -> float:
    path = np.asarray(path)
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0


def _ompl():
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    return ob, og


def plan(problem, cfg: PlannerConfig, seed: int) -> OMPLResult:
    """Plan one problem from ``start`` to ``goal_configuration`` and post-process it."""
    if cfg.planner not in PLANNERS:
        raise ValueError(f"unknown planner {cfg.planner!r}; known: {PLANNERS}")
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    exempt = np.asarray(cfg.self_exempt, dtype=np.int64).reshape(-1, 2)
    from elmp.robot.sphere_checker import SphereChecker  # (numba: only where a problem is planned)

    checker = SphereChecker(problem.scene, problem.tool, env_margin=cfg.env_margin, exempt_pairs=exempt)
    start = np.asarray(problem.start, dtype=np.float64)
    goal = None if problem.goal_configuration is None else np.asarray(problem.goal_configuration, dtype=np.float64)

    def fail(reason, plan_time=0.0, raw=0.0):
        return OMPLResult(problem.id, False, reason, None, 0.0, cfg.planner, plan_time, time.perf_counter() - t0,
                          raw, 0.0, seed, checker.env_margin)  # fmt: skip

    if goal is None:
        return fail("no_goal_configuration")
    if not checker.valid(start):
        return fail("start_invalid")
    if not checker.valid(goal):
        return fail("goal_invalid")
    if checker.motion_valid(start, goal):  # a straight line needs no planner
        raw = np.stack([start, goal])
        plan_time = time.perf_counter() - t0
    else:
        raw, plan_time = _ompl_plan(checker, start, goal, cfg, rng)
        restarts = cfg.restarts
        if raw is None and _can_rescue(cfg):
            rescue = SphereChecker(problem.scene, problem.tool, env_margin=cfg.rescue_margin, exempt_pairs=exempt)
            raw, t_rescue = _ompl_plan(rescue, start, goal, cfg, rng)
            plan_time += t_rescue
            restarts -= 1
            if raw is not None:
                checker = rescue
        if raw is None:
            return fail("no_solution", plan_time)
        if cfg.planner == "rrtconnect" and restarts > 1:
            # best of k: RRTConnect's first solution can take a long way round (another homotopy
            # class) that shortcutting cannot repair; k cheap runs, each lightly shortcut, pick the shortest
            from elmp.planning.postprocess import shortcut

            best = shortcut(raw, checker, rng, cfg.restart_shortcut_iters)
            for _ in range(restarts - 1):
                other, t_other = _ompl_plan(checker, start, goal, cfg, rng)
                plan_time += t_other
                if other is not None:
                    other = shortcut(other, checker, rng, cfg.restart_shortcut_iters)
                    if path_length(other) < path_length(best):
                        best = other
            raw = best
    try:
        traj, dt, _ = postprocess(raw, checker, rng, cfg.postprocess)
    except RejectedPath as e:
        return fail(e.reason, plan_time, path_length(raw))
    return OMPLResult(
        problem.id,
        True,
        "ok",
        traj.astype(np.float32),
        dt,
        cfg.planner,
        plan_time,
        time.perf_counter() - t0,
        path_length(raw),
        path_length(traj),
        seed,
        checker.env_margin,
    )


def _can_rescue(cfg: PlannerConfig) -> bool:
    return (cfg.planner == "rrtconnect" and cfg.restarts > 1 and cfg.rescue_margin is not None
            and cfg.rescue_margin < cfg.env_margin)  # fmt: skip


def _ompl_plan(checker, start, goal, cfg: PlannerConfig, rng):
    ob, og = _ompl()
    dof = len(start)
    space = ob.RealVectorStateSpace(dof)
    bounds = ob.RealVectorBounds(dof)
    for i in range(dof):
        bounds.setLow(i, float(checker.lower[i]))
        bounds.setHigh(i, float(checker.upper[i]))
    space.setBounds(bounds)
    lo, hi = checker.lower, checker.upper

    class Sampler(ob.StateSampler):  # seeded, so RRTConnect is reproducible across processes
        def sampleUniform(self, state):
            x = rng.uniform(lo, hi)
            for i in range(dof):
                state[i] = float(x[i])

        def sampleUniformNear(self, state, near, distance):
            x = np.clip(np.array([near[i] for i in range(dof)]) + rng.uniform(-distance, distance, dof), lo, hi)
            for i in range(dof):
                state[i] = float(x[i])

        def sampleGaussian(self, state, mean, stdDev):
            x = np.clip(np.array([mean[i] for i in range(dof)]) + rng.normal(0, stdDev, dof), lo, hi)
            for i in range(dof):
                state[i] = float(x[i])

    space.setStateSamplerAllocator(ob.StateSamplerAllocator(lambda sp: Sampler(sp)))
    si = ob.SpaceInformation(space)

    idx = range(dof)

    def to_np(s):
        return np.array([s[i] for i in idx])

    si.setStateValidityChecker(ob.StateValidityCheckerFn(lambda s: bool(checker.valid_in_bounds(to_np(s)))))

    class Motion(ob.MotionValidator):
        def checkMotion(self, s1, s2, *rest):
            return checker.motion_valid(to_np(s1), to_np(s2))

    mv = Motion(si)
    si.setMotionValidator(mv)
    si.setup()
    pdef = ob.ProblemDefinition(si)
    s, g = ob.State(space), ob.State(space)
    for i in range(dof):
        s[i], g[i] = float(start[i]), float(goal[i])
    pdef.setStartAndGoalStates(s, g)
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    planner = {"rrtconnect": og.RRTConnect, "bitstar": og.BITstar, "aitstar": og.AITstar}[cfg.planner](si)
    if cfg.planner == "rrtconnect" and cfg.range > 0:
        planner.setRange(cfg.range)
    planner.setProblemDefinition(pdef)
    planner.setup()
    t = time.perf_counter()
    status = planner.solve(cfg.time_limit)
    plan_time = time.perf_counter() - t
    if not pdef.hasExactSolution() or "Exact" not in str(status):
        return None, plan_time
    path = pdef.getSolutionPath()
    states = path.getStates()
    return np.array([to_np(st) for st in states]), plan_time


def plan_problem(problem, cfg: PlannerConfig, seed: int) -> dict:
    """:func:`plan` under the problem's own robot variant (its gripper opening) -> a plain dict
    (picklable, backend-independent): index-free fields of :class:`OMPLResult`."""
    from elmp.robot.description import robot_for, use_robot

    with use_robot(robot_for(problem)):
        r = plan(problem, cfg, seed)
    return {
        "problem_id": problem.id,
        "success": r.success,
        "reason": r.reason,
        "trajectory": r.trajectory,
        "dt": r.dt,
        "plan_time_s": r.plan_time_s,
        "total_time_s": r.total_time_s,
        "length": r.length,
        "raw_length": r.raw_length,
        "seed": r.seed,
        "planner": r.planner,
        "env_margin": r.env_margin,
    }
