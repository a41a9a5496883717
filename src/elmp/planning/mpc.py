"""A local reactive MPC baseline in the spirit of cuRobo's MPC.

At every control step t the planner optimises a short horizon of joint increments ``Δ (H,7)``
from the current configuration ``q_t`` with L-BFGS (strong-Wolfe line search, a few cost
evaluations) on :func:`step_cost`::

    w_env Σ_h Σ_k ReLU(ε − Φ_k(q_h)) + w_self Σ_h Σ_p ReLU(ε_self − d_p(q_h))
    + 1/H Σ_h (w_pos ‖p_h − p*‖² + w_rot ‖R_h − R*‖_F²) + w_limit Σ_h (limit excess)²
    + w_vel Σ_h ‖Δ_h‖² + w_acc Σ_h ‖Δ_h − Δ_{h−1}‖² + w_step Σ ReLU(|Δ| − max_step)²,
    q_h = q_t + Σ_{i≤h} Δ_i   (Δ_{−1}: the increment applied last)

with the same differentiable sphere/SDF costs as the trajectory optimiser
(:class:`elmp.planning.optimizer.Objective`, tool spheres included). The first
increment is applied, clamped to ±max_step per joint and to the joint limits; the plan shifted by
one step warm-starts the next one. The rollout stops when the TCP is within the position and
rotation tolerances (1 cm, 15°) or after ``max_steps`` increments. Being local and greedy it
gets stuck in front of obstacles (the paper reports 16 % success for cuRobo-MPC).

Same convention as the optimiser: :func:`plan` always returns a :class:`~elmp.types.Trajectory`
of the executed configurations ``(n+1, 7)`` (start first) with ``extras["success"]`` (reached
the target and every waypoint and edge passes the :class:`SphereChecker`) and
``extras["reason"]`` (``"ok"``, ``"step_cap"``, ``"collision"`` or ``"start_invalid"``); bad
input raises :class:`elmp.errors.InputError`. ``first_action_time_s`` is the time from the call
to the first increment, ``planning_time_s`` the time of the whole rollout.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from elmp.planning.optimizer import Objective, validate_problem
from elmp.protocol import MAX_STEPS, ORIENTATION_TOLERANCE_DEG, POSITION_TOLERANCE_M
from elmp.robot.ik import tcp_pose_errors
from elmp.robot.model import robot_model
from elmp.robot.sphere_checker import SphereChecker
from elmp.runtime import torch_threads
from elmp.timing import uniform_dt
from elmp.types import Problem, Trajectory


@dataclass(frozen=True)
class MPCConfig:
    """Settings of :func:`plan`; the weights multiply the terms of :func:`step_cost`."""

    max_steps: int = MAX_STEPS
    horizon: int = 3
    max_step: float = 0.05  # rad per joint per control step
    inner_iterations: int = 5  # L-BFGS iterations per control step
    max_evals: int = 8  # cost evaluations per control step (line search included)
    warm_start_decay: float = 1.0  # the shifted plan's new last increment = decay × the previous last
    # hinge margins below the optimiser's: a linear hinge still active at the target would hold
    # the TCP off it (the sampled targets clear obstacles by >= 1 cm, the arm itself by >= 0)
    margin: float = 0.02  # ε of the environment hinge (m)
    self_margin: float = 0.005  # ε of the self-collision hinge (m)
    w_env: float = 10.0
    w_self: float = 10.0
    w_pos: float = 10.0
    w_rot: float = 1.0
    w_limit: float = 100.0
    w_vel: float = 1.0e-3
    w_acc: float = 1.0e-2
    w_step: float = 1.0e3  # penalty on increments beyond ±max_step
    position_tolerance: float = POSITION_TOLERANCE_M
    rotation_tolerance_deg: float = ORIENTATION_TOLERANCE_DEG
    check_margin: float = 0.005  # SphereChecker env margin of the final validity check (m)
    dtype: torch.dtype = torch.float32
    device: str = "cpu"
    num_threads: int | None = 1  # torch intra-op threads while planning (restored); None: leave as is

    def __post_init__(self):
        if self.max_steps < 0 or self.horizon < 1 or self.inner_iterations < 1 or not self.max_step > 0:
            raise ValueError(f"need max_steps >= 0, horizon, inner_iterations >= 1, max_step > 0: {self}")


def step_cost(
    objective: Objective, q: torch.Tensor, delta: torch.Tensor, prev: torch.Tensor, cfg: MPCConfig
) -> torch.Tensor:
    """The cost of one control step (see the module docstring).

    Parameters
    ----------
    objective : Objective
        The problem's differentiable costs.
    q : torch.Tensor
        Current configuration (7,).
    delta : torch.Tensor
        Joint increments of the horizon (H,7).
    prev : torch.Tensor
        The increment applied at the previous step (7,) (zeros at the first step).
    cfg : MPCConfig

    Returns
    -------
    torch.Tensor
        Scalar cost.
    """
    qs = q[None] + torch.cumsum(delta, dim=0)  # (H,7)
    c = objective.state_costs(qs)
    H = qs.shape[0]
    dd = torch.diff(torch.cat([prev[None], delta]), dim=0)
    return (
        cfg.w_env * c["env"].sum()
        + cfg.w_self * c["self"].sum()
        + (cfg.w_pos * c["pos"].sum() + cfg.w_rot * c["rot"].sum()) / H
        + cfg.w_limit * c["limit"].sum()
        + cfg.w_vel * (delta * delta).sum()
        + cfg.w_acc * (dd * dd).sum()
        + cfg.w_step * (torch.relu(delta.abs() - cfg.max_step) ** 2).sum()
    )


def plan(problem: Problem, cfg: MPCConfig = MPCConfig(), seed: int = 0) -> Trajectory:
    """Roll the MPC out from ``problem.start`` toward ``problem.target`` (see the module docstring).

    Parameters
    ----------
    problem : Problem
        Scene, tool, start (7,) and target TCP pose.
    cfg : MPCConfig
        Horizon, step limit, inner iterations, weights, tolerances, dtype and device.
    seed : int
        Unused (the MPC is deterministic); accepted for the common ``plan(problem, cfg, seed)`` signature.

    Returns
    -------
    Trajectory
        ``configurations (n+1,7)`` float64 (n ≤ ``cfg.max_steps`` increments), ``dt`` from
        :func:`~elmp.timing.uniform_dt`, and ``extras``: ``success``,
        ``reason``, ``reached``, ``collision_free`` (sphere check of waypoints and edges),
        ``steps``, ``position_error``, ``rotation_error_deg``.
    """
    del seed
    with torch_threads(cfg.num_threads):
        return _rollout(problem, cfg)


def _rollout(problem: Problem, cfg: MPCConfig) -> Trajectory:
    t0 = time.perf_counter()
    model = robot_model(cfg.dtype, cfg.device)
    robot = model.robot
    start, T_target = validate_problem(problem, robot)
    checker = SphereChecker(problem.scene, problem.tool, robot=robot, env_margin=cfg.check_margin)
    objective = Objective(problem, cfg, model)
    t = {"dtype": model.dtype, "device": model.device}
    lower, upper = objective.lower, objective.upper

    def errors(qn: np.ndarray):
        pos, rot = tcp_pose_errors(model, qn[None], T_target)
        return float(pos[0]), float(rot[0])

    path = [start.copy()]
    first_action = None
    pos, rot = errors(start)
    reached = pos < cfg.position_tolerance and rot < cfg.rotation_tolerance_deg
    start_ok = checker.valid(start)
    q = torch.as_tensor(start, **t)
    u_warm = torch.zeros(cfg.horizon, robot.dof, **t)
    prev = torch.zeros(robot.dof, **t)
    steps = 0
    while start_ok and not reached and steps < cfg.max_steps:
        u = u_warm.clone().requires_grad_(True)
        opt = torch.optim.LBFGS(
            [u],
            lr=1.0,
            max_iter=cfg.inner_iterations,
            max_eval=cfg.max_evals,
            history_size=10,
            line_search_fn="strong_wolfe",
        )

        def closure(u=u, opt=opt, q=q, prev=prev):
            opt.zero_grad(set_to_none=True)
            c = step_cost(objective, q, u, prev, cfg)
            c.backward()
            return c

        opt.step(closure)
        with torch.no_grad():
            delta = u.detach().clamp(-cfg.max_step, cfg.max_step)
            q_next = torch.maximum(torch.minimum(q + delta[0], upper), lower)
            prev = q_next - q
            q = q_next
            u_warm = torch.cat([delta[1:], cfg.warm_start_decay * delta[-1:]])
        if first_action is None:
            first_action = time.perf_counter() - t0
        steps += 1
        qn = q.double().cpu().numpy()
        path.append(qn)
        pos, rot = errors(qn)
        reached = pos < cfg.position_tolerance and rot < cfg.rotation_tolerance_deg

    traj = np.stack(path)
    free = bool(start_ok and checker.path_valid(traj) and checker.valid_many(traj).all())
    if not start_ok:
        reason = "start_invalid"
    elif not reached:
        reason = "step_cap"
    elif not free:
        reason = "collision"
    else:
        reason = "ok"
    elapsed = time.perf_counter() - t0
    return Trajectory(
        problem_id=problem.id,
        configurations=traj,
        dt=uniform_dt(traj),
        planner="mpc",
        planning_time_s=elapsed,
        first_action_time_s=elapsed if first_action is None else first_action,
        extras={
            "success": reason == "ok",
            "reason": reason,
            "reached": bool(reached),
            "collision_free": free,
            "steps": steps,
            "position_error": pos,
            "rotation_error_deg": rot,
        },
    )
