"""Trajectory-optimisation baseline in the spirit of cuRobo's trajopt.

:func:`plan` turns one :class:`~elmp.types.Problem` into a fixed-length joint trajectory:

1. *Goals*: analytic IK (``frankik``) of the target TCP pose over a sweep of q7, kept when inside
   the joint limits and free under the sphere model with the tool (:class:`SphereChecker`),
   deduplicated and sorted by joint distance from the start; damped-least-squares IK from random
   seeds when the analytic solver yields nothing.
2. *Seeds* ``q (S,T,7)``: one straight line start → goal per goal, the rest straight lines with a
   random sinusoidal via-bump ``sin(πs)·δ``; the start row is fixed.
3. *Optimisation*: all seeds as one batch with Adam (cosine-decayed step, joint limits by
   projection) on :meth:`Objective.trajectory_cost`:
   ``w_env Σ_t Σ_k ReLU(ε − Φ_k(q_t)) + w_self Σ_t Σ_p ReLU(ε_self − d_p(q_t))
   + w_vel (T−1) Σ‖Δq‖² + w_acc (T−1)³ Σ‖Δ²q‖² + w_pos ‖p_T − p*‖² + w_rot ‖R_T − R*‖_F² + w_limit (limit excess)²``
   over every robot *and tool* sphere (the SDF of :mod:`elmp.geometry.sdf`, evaluated sparsely:
   see :class:`EnvHinge`).
   Collision terms count at the waypoints and at ``edge_samples`` states inside every edge.
4. *Selection*: every ``check_every`` iterations (and when the iterations or the time budget run
   out) the final waypoints are projected back onto the target by a few DLS-IK steps, the seeds
   are ranked by cost, and the first one whose final TCP is within the tolerances and whose
   waypoints and edges all pass the :class:`SphereChecker` (conservative advancement along every
   edge, margin ``check_margin``) is returned at once. At iteration 0 only the straight lines
   are eligible (a valid straight line is returned unoptimised: it is the shortest path).

Convention (shared with :mod:`elmp.planning.mpc`): :func:`plan` always returns a
:class:`~elmp.types.Trajectory`; ``extras["success"]`` says whether it is a valid solution under
the sphere model and ``extras["reason"]`` is ``"ok"`` or why not (``"start_invalid"``,
``"no_ik_solution"``, ``"no_valid_seed"`` after all iterations, ``"no_valid_seed_in_time"`` when
``time_budget_s`` ran out first). On failure the lowest-cost seed is still returned
(or the start alone, shape (1,7), when there was nothing to optimise), so an evaluator can score
it. Bad input (non-finite start or target, start outside the joint limits) raises
:class:`elmp.errors.InputError`. ``first_action_time_s`` equals ``planning_time_s``: a
trajectory optimiser has no first action before it is done.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.geometry.sdf import box_sdf, cylinder_sdf, sphere_sdf
from elmp.protocol import ORIENTATION_TOLERANCE_DEG, POSITION_TOLERANCE_M
from elmp.robot.description import RobotDescription
from elmp.robot.ik import collision_free_goals, dls_ik, tcp_pose_errors
from elmp.robot.model import RobotModel, pack_tool_spheres, robot_model
from elmp.robot.sphere_checker import SphereChecker
from elmp.runtime import torch_threads
from elmp.timing import uniform_dt
from elmp.types import Problem, Trajectory


@dataclass(frozen=True)
class OptimizerConfig:
    """Settings of :func:`plan`. Weights multiply the terms of :meth:`Objective.trajectory_cost`."""

    n_seeds: int = 12
    n_waypoints: int = 50  # as the expert trajectories
    n_goals: int = 4  # distinct IK goals seeded with a straight line each
    n_q7: int = 16  # q7 values swept by the analytic IK
    goal_separation: float = 0.2  # rad (max-abs): IK goals closer than this are duplicates
    via_std: float = 0.6  # rad: std of the via-bump of the random seeds
    iterations: int = 300
    check_every: int = 10
    refine_iterations: int = 5  # DLS-IK steps projecting the final waypoints onto the target before a check
    lr: float = 0.03  # Adam step (rad) of the interior waypoints, cosine-decayed to lr_final
    lr_final: float = 0.001
    goal_lr_scale: float = 0.25  # the final waypoint moves slower: it starts on an exact IK solution
    time_budget_s: float = 20.0
    edge_samples: int = 1  # interpolated states per edge that the collision hinges also cost
    margin: float = 0.03  # ε of the environment hinge (m)
    self_margin: float = 0.01  # ε of the self-collision hinge (m)
    w_env: float = 100.0
    w_self: float = 100.0
    w_vel: float = 1.0
    w_acc: float = 0.01
    w_pos: float = 1.0e4
    w_rot: float = 1.0e3
    w_limit: float = 1.0e3
    check_margin: float = 0.005  # SphereChecker env margin of the final validity check (m)
    position_tolerance: float = POSITION_TOLERANCE_M
    rotation_tolerance_deg: float = ORIENTATION_TOLERANCE_DEG
    dtype: torch.dtype = torch.float32
    device: str = "cpu"
    # torch intra-op threads while planning (restored afterwards); None leaves torch's setting.
    # The tensors are small: on a loaded 2-core machine two threads made each cost call ~10x slower.
    num_threads: int | None = 1

    def __post_init__(self):
        if self.n_waypoints < 3 or self.n_seeds < 1 or self.n_goals < 1 or self.check_every < 1:
            raise ValueError(f"need n_waypoints >= 3 and n_seeds, n_goals, check_every >= 1: {self}")
        if not (0 < self.lr_final <= self.lr):
            raise ValueError(f"need 0 < lr_final <= lr, got {self.lr_final}, {self.lr}")


# --------------------------------------------------------------------------- shared pieces


def validate_problem(problem: Problem, robot: RobotDescription) -> tuple[np.ndarray, np.ndarray]:
    """-> start (dof,) float64, T_target (4,4); raises InputError on non-finite or out-of-limit input.

    Problems built in code skip :meth:`Problem.from_dict`'s validation, so the planners repeat it."""
    start = np.asarray(problem.start, dtype=np.float64)
    if start.shape != (robot.dof,):
        raise InputError(f"expected {robot.dof} joint values, got shape {start.shape}", "problem.start")
    if not np.isfinite(start).all():
        raise InputError(f"must be finite, got {start.tolist()}", "problem.start")
    robot.check_within_limits(start, "problem.start")
    p = np.asarray(problem.target.position, dtype=np.float64)
    qt = np.asarray(problem.target.quaternion, dtype=np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise InputError(f"expected 3 finite numbers, got {problem.target.position}", "problem.target.position")
    if qt.shape != (4,) or not np.isfinite(qt).all() or abs(np.linalg.norm(qt) - 1.0) > 1e-3:
        raise InputError(
            f"expected a finite unit quaternion, got {problem.target.quaternion}", "problem.target.quaternion"
        )
    return start, problem.target.matrix


class EnvHinge:
    """Exact ``ReLU(ε − (Φ(c) − r))`` of spheres against one scene, evaluated sparsely.

    ``Φ`` is the scene SDF of :mod:`elmp.geometry.sdf` (the same box / cylinder / sphere formulas
    as :func:`~elmp.geometry.sdf.scene_sdf`), but only on the sphere-primitive pairs whose bounding
    spheres are closer than ε (a no-grad broad phase): every other pair has ``φ − r ≥ ε`` and adds
    nothing to the hinge, so the value and gradient equal those of the dense
    ``ReLU(ε − RobotModel.env_distance)`` at a fraction of its cost (most pairs are far apart)."""

    def __init__(self, scene, eps: float, dtype: torch.dtype = torch.float32, device="cpu"):
        self.eps = float(eps)
        t = {"dtype": dtype, "device": torch.device(device)}
        obs = [o for o in scene.obstacles if not o.is_padding]
        boxes = [o for o in obs if isinstance(o, Box)]
        cyls = [o for o in obs if isinstance(o, Cylinder)]
        sphs = [o for o in obs if isinstance(o, Sphere)]
        self.kinds = (len(boxes), len(cyls), len(sphs))
        prims = boxes + cyls + sphs
        self.n = len(prims)
        T = np.array([o.T for o in prims]).reshape(-1, 4, 4)
        self.R = torch.as_tensor(T[:, :3, :3], **t)  # (N,3,3) world-from-primitive
        self.c = torch.as_tensor(T[:, :3, 3], **t)  # (N,3)
        par = np.zeros((self.n, 3))  # box: half extents; cylinder: (r, half height, 0); sphere: (r, 0, 0)
        bound = np.zeros(self.n)  # bounding-sphere radius about the primitive's centre
        for j, o in enumerate(prims):
            if isinstance(o, Box):
                par[j] = o.half_extents
                bound[j] = np.linalg.norm(o.half_extents)
            elif isinstance(o, Cylinder):
                par[j, :2] = o.radius, o.height / 2
                bound[j] = math.hypot(o.radius, o.height / 2)
            else:
                par[j, 0] = o.radius
                bound[j] = o.radius
        self.par = torch.as_tensor(par, **t)
        self.bound = torch.as_tensor(bound, **t)
        self.kind = torch.as_tensor(np.repeat([0, 1, 2], self.kinds), dtype=torch.long, device=t["device"])
        self.cloud = getattr(scene, "cloud", None)  # ‖x − p(x)‖ − radius to its nearest point (KD-tree)

    def __call__(self, centres: torch.Tensor, radii: torch.Tensor) -> torch.Tensor:
        """centres (B,K,3) world, radii (B,K) -> hinge (B,K) ≥ 0 (0 for padding rows with r = −FAR)."""
        B, K, _ = centres.shape
        x = centres.reshape(B * K, 3)
        r = radii.reshape(B * K)
        cloud_d = None
        if self.cloud is not None:
            near = self.cloud.points[self.cloud.nearest(x.detach().cpu().numpy())]
            diff = x - torch.as_tensor(near, dtype=x.dtype, device=x.device)
            cloud_d = diff.square().sum(-1).clamp_min(1e-18).sqrt() - self.cloud.radius - r
        if self.n == 0:
            if cloud_d is None:
                return x.new_zeros(B, K)
            return torch.relu(self.eps - cloud_d).view(B, K)
        with torch.no_grad():
            near = torch.cdist(x, self.c) - self.bound - r[:, None] < self.eps  # (BK,N)
            k, j = torch.nonzero(near, as_tuple=True)
        out = x.new_full((B * K,), self.eps)
        ks, ds = [], []
        for code in range(3):
            m = self.kind[j] == code
            if not bool(m.any()):
                continue
            kk, jj = k[m], j[m]
            local = ((x[kk] - self.c[jj])[:, None, :] @ self.R[jj])[:, 0]  # Rᵀ(x − c) as a row vector
            par = self.par[jj]
            if code == 0:
                d = box_sdf(local, par)
            elif code == 1:
                d = cylinder_sdf(local, par[:, 0], par[:, 1])
            else:
                d = sphere_sdf(local, par[:, 0])
            ks.append(kk)
            ds.append(d - r[kk])
        if ks:
            out = out.scatter_reduce(0, torch.cat(ks), torch.cat(ds), "amin", include_self=True)
        if cloud_d is not None:
            out = torch.minimum(out, cloud_d)
        return torch.relu(self.eps - out).view(B, K)


class Objective:
    """The differentiable costs of one problem: collision hinges, smoothness, target, joint limits.

    Holds the problem's scene (as an :class:`EnvHinge`), tool spheres and target as tensors of
    ``cfg.dtype`` on ``cfg.device``; :class:`~elmp.planning.mpc` reuses the pieces."""

    def __init__(self, problem: Problem, cfg, model: RobotModel | None = None):
        self.cfg = cfg
        self.model = model or robot_model(cfg.dtype, cfg.device)
        t = {"dtype": self.model.dtype, "device": self.model.device}
        self.tool_spheres = None if problem.tool is None else pack_tool_spheres([problem.tool], **t)  # (1,S,4)
        self.env = EnvHinge(problem.scene, cfg.margin, **t)
        T = torch.as_tensor(problem.target.matrix, **t)
        self.p_target, self.R_target = T[:3, 3], T[:3, :3]
        self.lower, self.upper = self.model.lower.to(**t), self.model.upper.to(**t)
        # self pairs as indices into all_spheres' rows (robot spheres, then tool spheres), in the
        # order of RobotModel.self_distance: robot pairs, then tool sphere s × hit sphere h (s-major)
        m = self.model
        M = m.num_robot_spheres
        a, b = m.self_pairs[:, 0], m.self_pairs[:, 1]
        if self.tool_spheres is not None:
            S, Q = self.tool_spheres.shape[1], len(m.tool_hit_spheres)
            s_idx = torch.arange(S, device=m.device).repeat_interleave(Q)
            a = torch.cat([a, M + s_idx])
            b = torch.cat([b, m.tool_hit_spheres.repeat(S)])
        self.pair_a, self.pair_b = a, b
        self._pair_flat = None  # a * K + b for the sphere count K of all_spheres, set on first use

    def self_hinge(self, centres: torch.Tensor, radii: torch.Tensor) -> torch.Tensor:
        """centres (N,K,3), radii (N,K) of all_spheres -> Σ_p ReLU(ε_self − d_p) (N,) over the pairs
        of :meth:`RobotModel.self_distance`; the gradient is formed only for the pairs closer than ε_self."""
        eps = self.cfg.self_margin
        K = centres.shape[1]
        if self._pair_flat is None or self._pair_flat[0] != K:
            self._pair_flat = (K, self.pair_a * K + self.pair_b)
        with torch.no_grad():  # broad phase: all pair distances from one (K,K) matrix per row
            rsum = radii[:, self.pair_a] + radii[:, self.pair_b]
            d = torch.cdist(centres, centres).flatten(1)[:, self._pair_flat[1]] - rsum
            n, p = torch.nonzero(d < eps, as_tuple=True)
        out = centres.new_zeros(centres.shape[0])
        if len(n):
            ia, ib = self.pair_a[p], self.pair_b[p]
            diff = centres[n, ia] - centres[n, ib]
            dn = torch.where((diff * diff).sum(-1) > 0, (diff * diff).sum(-1), torch.ones_like(diff[:, 0])).sqrt()
            dp = dn - radii[n, ia] - radii[n, ib]
            out = out.index_add(0, n, torch.relu(eps - dp))
        return out

    def _tools(self, n: int):
        return None if self.tool_spheres is None else self.tool_spheres.expand(n, -1, -1)

    def state_costs(self, q: torch.Tensor) -> dict[str, torch.Tensor]:
        """q (N,7) -> per configuration (N,): ``env`` Σ_k ReLU(ε − Φ_k), ``self`` Σ_p ReLU(ε_self − d_p),
        ``pos`` ‖p − p*‖², ``rot`` ‖R − R*‖_F², ``limit`` Σ_j (excess over the joint limits)²."""
        f = self.model.frames(q)
        ts = self._tools(q.shape[0])
        c, r = self.model.all_spheres(f, ts)
        env = self.env(c, self.model.env_radii(r)).sum(1)  # the fixed base is not checked against the scene
        slf = self.self_hinge(c, r)
        T = self.model.tcp(f)
        pos = ((T[:, :3, 3] - self.p_target) ** 2).sum(-1)
        rot = ((T[:, :3, :3] - self.R_target) ** 2).sum((-2, -1))
        limit = (torch.relu(q - self.upper) ** 2 + torch.relu(self.lower - q) ** 2).sum(-1)
        return {"env": env, "self": slf, "pos": pos, "rot": rot, "limit": limit}

    def trajectory_cost(self, q: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """q (S,T,7) -> total cost (S,) and its terms (S,) each (see the module docstring).

        Collisions and limits count at waypoints 1..T−1 (the start is fixed) and at
        ``cfg.edge_samples`` evenly spaced states inside every edge (so that a thin obstacle cannot
        slip between two collision-free waypoints); the target counts at waypoint T−1."""
        cfg = self.cfg
        S, T, dof = q.shape
        E = cfg.edge_samples
        states = [q[:, 1:]] + [q[:, :-1] + (e / (E + 1)) * (q[:, 1:] - q[:, :-1]) for e in range(1, E + 1)]
        n = (E + 1) * (T - 1)
        parts = self.state_costs(torch.cat(states, dim=1).reshape(S * n, dof))
        parts = {k: v.view(S, n) for k, v in parts.items()}
        v = q.diff(dim=1)
        a = v.diff(dim=1)
        terms = {
            "env": parts["env"].sum(1),
            "self": parts["self"].sum(1),
            "vel": (T - 1) * (v * v).sum((1, 2)),
            "acc": (T - 1) ** 3 * (a * a).sum((1, 2)),
            "pos": parts["pos"][:, T - 2],
            "rot": parts["rot"][:, T - 2],
            "limit": parts["limit"].sum(1),
        }
        w = {
            "env": cfg.w_env,
            "self": cfg.w_self,
            "vel": cfg.w_vel,
            "acc": cfg.w_acc,
            "pos": cfg.w_pos,
            "rot": cfg.w_rot,
            "limit": cfg.w_limit,
        }
        total = sum(w[k] * terms[k] for k in terms)
        return total, terms


# --------------------------------------------------------------------------- goals and seeds


def ik_goals(
    problem: Problem, checker: SphereChecker, cfg: OptimizerConfig, rng: np.random.Generator, model: RobotModel
) -> tuple[np.ndarray, str]:
    """The optimizer's goals: :func:`elmp.robot.ik.collision_free_goals` with ``cfg``'s counts and tolerances."""
    return collision_free_goals(
        model, problem.target.matrix, problem.start, checker.valid_many, n_goals=cfg.n_goals, n_q7=cfg.n_q7,
        separation=cfg.goal_separation, position_tolerance=cfg.position_tolerance,
        rotation_tolerance_deg=cfg.rotation_tolerance_deg, rng=rng,
    )  # fmt: skip


def initial_seeds(
    start: np.ndarray, goals: np.ndarray, cfg: OptimizerConfig, rng: np.random.Generator, lower, upper
) -> np.ndarray:
    """start (7,), goals (G,7) -> seeds (S,T,7): straight lines to each goal (up to S), then the
    remaining seeds cycle through the goals with a random bump ``sin(πs)·δ``, δ ~ N(0, via_std²)."""
    G = len(goals)
    s = np.linspace(0.0, 1.0, cfg.n_waypoints)[None, :, None]
    out = []
    for i in range(cfg.n_seeds):
        g = goals[i % G]
        line = (1 - s[0]) * start + s[0] * g
        if i >= G:
            line = line + np.sin(np.pi * s[0]) * rng.normal(0.0, cfg.via_std, start.shape)
        out.append(np.clip(line, lower, upper))
    return np.stack(out)


# --------------------------------------------------------------------------- planning


def _select(
    q: np.ndarray,
    cost: np.ndarray,
    checker: SphereChecker,
    model: RobotModel,
    T_target: np.ndarray,
    cfg: OptimizerConfig,
    candidates: np.ndarray | None = None,
) -> int | None:
    """Index of the lowest-cost seed of q (S,T,7) (among ``candidates``, default all) whose final
    TCP is within the tolerances and whose waypoints and edges pass the sphere check."""
    pos, rot = tcp_pose_errors(model, q[:, -1], T_target)
    order = np.argsort(cost)
    if candidates is not None:
        order = order[np.isin(order, candidates)]
    for i in order:
        if pos[i] >= cfg.position_tolerance or rot[i] >= cfg.rotation_tolerance_deg:
            continue
        if checker.valid_many(q[i]).all() and checker.path_valid(q[i]):
            return int(i)
    return None


def refine_goals(model: RobotModel, q_end: torch.Tensor, T_target: np.ndarray, iters: int) -> torch.Tensor:
    """Project final waypoints q_end (S,7) back onto the target pose: a few damped-least-squares IK
    steps from where the optimiser left them (the target cost holds them only to ≈ Adam's step)."""
    if iters <= 0:
        return q_end
    T = torch.as_tensor(T_target, dtype=model.dtype, device=model.device).expand(q_end.shape[0], 4, 4)
    q, _ = dls_ik(model.kin, T, q_end.detach(), iters=iters, damping=1e-4)
    return q


def resample_path(path: np.ndarray, n: int) -> np.ndarray:
    """path (T,dof) -> (n,dof) evenly spaced by arc length in joint space (first and last kept):
    :func:`~elmp.planning.postprocess.resample_polyline`."""
    from elmp.planning.postprocess import resample_polyline

    return resample_polyline(path, n)


def plan(problem: Problem, cfg: OptimizerConfig = OptimizerConfig(), seed: int = 0, init=None) -> Trajectory:
    """Plan ``problem`` by batched trajectory optimisation (see the module docstring).

    Parameters
    ----------
    problem : Problem
        Scene, tool, start (7,) and target TCP pose.
    cfg : OptimizerConfig
        Seeds, iterations, weights, margins, tolerances, dtype and device.
    seed : int
        Seeds the random via-points and the DLS-IK fallback: same seed, same result.
    init : array-like (T', dof), optional
        A path to refine (e.g. a policy rollout): resampled to ``cfg.n_waypoints`` (its start
        replaced by the problem's), it takes the place of the last random seed and is eligible
        at the first check like the straight lines.

    Returns
    -------
    Trajectory
        ``configurations (T,7)`` float64 (T = ``cfg.n_waypoints``; (1,7) when nothing could be
        optimised), ``dt`` from :func:`~elmp.timing.uniform_dt`, and
        ``extras``: ``success``, ``reason``, ``goal_source``, ``n_goals``, ``iterations``,
        ``seed_index``, ``position_error``, ``rotation_error_deg``, ``cost``.
    """
    with torch_threads(cfg.num_threads):
        return _plan(problem, cfg, seed, init)


def _plan(problem: Problem, cfg: OptimizerConfig, seed: int, init=None) -> Trajectory:
    t0 = time.perf_counter()
    model = robot_model(cfg.dtype, cfg.device)
    robot = model.robot
    start, T_target = validate_problem(problem, robot)
    rng = np.random.default_rng(seed)
    checker = SphereChecker(problem.scene, problem.tool, robot=robot, env_margin=cfg.check_margin)

    def result(q: np.ndarray, reason: str, **extras) -> Trajectory:
        q = np.asarray(q, dtype=np.float64)
        pos, rot = tcp_pose_errors(model, q[-1:], T_target)
        elapsed = time.perf_counter() - t0
        return Trajectory(
            problem_id=problem.id,
            configurations=q,
            dt=uniform_dt(q),
            planner="optimizer",
            planning_time_s=elapsed,
            first_action_time_s=elapsed,
            extras={
                "success": reason == "ok",
                "reason": reason,
                "position_error": float(pos[0]),
                "rotation_error_deg": float(rot[0]),
                **extras,
            },
        )

    if not checker.valid(start):
        return result(start[None], "start_invalid", goal_source="none", n_goals=0, iterations=0)
    goals, source = ik_goals(problem, checker, cfg, rng, model)
    if not len(goals):
        return result(start[None], "no_ik_solution", goal_source=source, n_goals=0, iterations=0)
    info = {"goal_source": source, "n_goals": len(goals)}
    seeds = initial_seeds(start, goals, cfg, rng, robot.lower, robot.upper)
    eligible = np.arange(min(len(goals), cfg.n_seeds))  # the straight lines
    if init is not None:
        path = resample_path(init, cfg.n_waypoints)
        path[0] = start
        seeds[-1] = np.clip(path, robot.lower, robot.upper)
        eligible = np.union1d(eligible, [cfg.n_seeds - 1])
        info["init"] = True

    objective = Objective(problem, cfg, model)
    t = {"dtype": model.dtype, "device": model.device}
    q_start = torch.as_tensor(start, **t).expand(cfg.n_seeds, 1, robot.dof)
    x_mid = torch.as_tensor(seeds[:, 1:-1], **t).clone().requires_grad_(True)  # (S,T-2,7)
    x_end = torch.as_tensor(seeds[:, -1:], **t).clone().requires_grad_(True)  # (S,1,7)
    opt = torch.optim.Adam([{"params": [x_mid], "lr": cfg.lr}, {"params": [x_end], "lr": cfg.lr * cfg.goal_lr_scale}])
    base_lr = [g["lr"] for g in opt.param_groups]
    lower, upper = objective.lower, objective.upper

    it = 0
    while True:
        out_of_time = time.perf_counter() - t0 > cfg.time_budget_s
        if it % cfg.check_every == 0 or it == cfg.iterations or out_of_time:
            with torch.no_grad():  # snap the goals onto the target pose, then judge the seeds
                x_end.copy_(refine_goals(model, x_end[:, 0], T_target, cfg.refine_iterations)[:, None])
                q = torch.cat([q_start, x_mid, x_end], dim=1)
                total, _ = objective.trajectory_cost(q)
            q_np = q.detach().double().cpu().numpy()
            cost_np = total.detach().double().cpu().numpy()
            # the first check judges the straight lines only: a random bump is accepted once optimised
            cand = eligible if it == 0 else None
            best = _select(q_np, cost_np, checker, model, T_target, cfg, cand)
            if best is not None:
                return result(q_np[best], "ok", iterations=it, seed_index=best, cost=float(cost_np[best]), **info)
            if it == cfg.iterations or out_of_time:
                i = int(np.argmin(cost_np))
                reason = "no_valid_seed" if it == cfg.iterations else "no_valid_seed_in_time"
                return result(q_np[i], reason, iterations=it, seed_index=i, cost=float(cost_np[i]), **info)
        total, _ = objective.trajectory_cost(torch.cat([q_start, x_mid, x_end], dim=1))
        opt.zero_grad(set_to_none=True)
        total.sum().backward()
        # cosine decay of every group's step from its initial value to lr_final / lr of it
        frac = 0.5 * (1 + math.cos(math.pi * min(it, cfg.iterations) / max(cfg.iterations, 1)))
        ratio = cfg.lr_final / cfg.lr
        for g, lr0 in zip(opt.param_groups, base_lr):
            g["lr"] = lr0 * (ratio + (1 - ratio) * frac)
        opt.step()
        with torch.no_grad():
            x_mid.copy_(torch.maximum(torch.minimum(x_mid, upper), lower))
            x_end.copy_(torch.maximum(torch.minimum(x_end, upper), lower))
        it += 1
