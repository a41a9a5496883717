"""Inverse kinematics: a robot's analytic solver where it has one (a per-robot hook:
``RobotDescription.analytic_ik`` names an entry of :data:`ANALYTIC_IK`), batched damped least
squares for any arm.

The Panda's is ``frankik``: ``frankik.ik_full`` expects the *flange* pose (``panda_link8``) and
returns up to four solutions for a given q7; :func:`panda_ik` converts our TCP pose to the
flange, sweeps q7 and keeps only solutions inside the datasheet limits whose FK reproduces the
pose. A second arm with an analytic solver adds an entry to :data:`ANALYTIC_IK`; without one it
gets :func:`dls_ik`.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from elmp.geometry.transforms import rotation_angle_between_np
from elmp.protocol import ORIENTATION_TOLERANCE_DEG, POSITION_TOLERANCE_M
from elmp.robot.description import REVOLUTE, RobotDescription

if TYPE_CHECKING:
    import torch

    from elmp.robot.kinematics import Kinematics
    from elmp.robot.model import RobotModel


@lru_cache(maxsize=4)
def _T_tcp_flange(robot: RobotDescription) -> np.ndarray:
    from elmp.robot.compiled import fk_frames

    F = fk_frames(robot, robot.neutral)[0]
    return np.linalg.inv(F[robot.frame_index(robot.tcp)]) @ F[robot.frame_index(robot.flange)]


def panda_ik(robot: RobotDescription, T_world_tcp: np.ndarray, q7_values, tol: float = 1e-6) -> np.ndarray:
    """All analytic solutions (K,7) reaching the TCP pose (4,4), over the given q7 values."""
    import frankik

    T_flange = np.ascontiguousarray(np.asarray(T_world_tcp, dtype=np.float64) @ _T_tcp_flange(robot))
    sols = [frankik.ik_full(T_flange, None, float(q7)) for q7 in q7_values]
    s = np.concatenate(sols) if sols else np.zeros((0, robot.dof))
    s = s[np.isfinite(s).all(axis=1)]
    return s[robot.within_limits(s, tol)]


#: analytic IK solvers by name: ``(robot, T_world_tcp (4,4), free-joint values) -> solutions (K,dof)``
ANALYTIC_IK: dict[str, Callable[[RobotDescription, np.ndarray, np.ndarray], np.ndarray]] = {"frankik": panda_ik}


def analytic_ik(robot: RobotDescription, T_world_tcp: np.ndarray, free_values) -> np.ndarray:
    """The robot's analytic IK solutions (K,dof) of a TCP pose over values of its free joint
    (``robot.ik_free_joint``, e.g. q7 of the Panda); (0,dof) when it has no analytic solver."""
    if robot.analytic_ik is None:
        return np.zeros((0, robot.dof))
    if robot.analytic_ik not in ANALYTIC_IK:
        from elmp.errors import InputError

        raise InputError(f"unknown analytic IK {robot.analytic_ik!r}; known: {sorted(ANALYTIC_IK)}",
                         "robot.analytic_ik")  # fmt: skip
    return ANALYTIC_IK[robot.analytic_ik](robot, T_world_tcp, np.atleast_1d(free_values))


def free_joint_samples(robot: RobotDescription, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """``n`` values of the robot's IK free joint: uniform random with ``rng``, else evenly
    spaced over its limits ((0,) without a free joint)."""
    j = robot.ik_free_joint
    if j is None:
        return np.zeros(0)
    lo, hi = robot.lower[j], robot.upper[j]
    return rng.uniform(lo, hi, n) if rng is not None else np.linspace(lo, hi, n)


def dls_ik(
    kin: Kinematics,
    T_target: torch.Tensor,
    q0: torch.Tensor,
    frame: str | None = None,
    iters: int = 100,
    damping: float = 1e-2,
    rot_weight: float = 0.3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Batched damped-least-squares IK for any serial arm.

    T_target (B,4,4) of ``frame`` (default the TCP), q0 (B,dof) seeds ->
    (q (B,dof) clamped to limits, residual (B,) = ‖Δp‖ + rot_weight·‖Δθ‖).
    The Jacobian comes from autograd through the same FK everything else uses."""
    import torch

    frame = frame or kin.robot.tcp
    fi = kin.robot.frame_index(frame)
    q = q0.clone().to(kin.dtype)
    T_target = T_target.to(kin.dtype)

    def err(qq, F=None):
        T = (kin(qq) if F is None else F)[:, fi]
        dp = T_target[:, :3, 3] - T[:, :3, 3]
        Rerr = T_target[:, :3, :3] @ T[:, :3, :3].transpose(1, 2)
        # small-angle rotation vector of R_target R^T
        w = 0.5 * torch.stack(
            [Rerr[:, 2, 1] - Rerr[:, 1, 2], Rerr[:, 0, 2] - Rerr[:, 2, 0], Rerr[:, 1, 0] - Rerr[:, 0, 1]], -1
        )
        return torch.cat([dp, rot_weight * w], -1)

    # geometric Jacobian: actuated joints that are ancestors of the frame
    anc, i = [], fi
    while i >= 0:
        anc.append(i)
        i = kin.robot.parent[i]
    joints = [(f, kin.robot.joint_index[f]) for f in sorted(anc) if kin.robot.joint_index[f] >= 0]
    jf = [f for f, _ in joints]
    jq = [j for _, j in joints]
    axes = kin.axis[jf]  # (A,3) local axes
    revolute = torch.tensor([kin.robot.joint_type[f] == REVOLUTE for f in jf], device=q.device)[None, :, None]
    eye = torch.eye(6, dtype=kin.dtype, device=q.device)
    weight = torch.tensor([1, 1, 1, rot_weight, rot_weight, rot_weight], dtype=kin.dtype, device=q.device)
    for _ in range(iters):
        F = kin(q)
        Tj = F[:, jf]  # (B,A,4,4); the joint rotates about its own frame's axis through its origin
        z = (Tj[..., :3, :3] @ axes[None, :, :, None])[..., 0]
        pe = F[:, fi, None, :3, 3]
        Jv = torch.where(revolute, torch.cross(z, pe - Tj[..., :3, 3], dim=-1), z)
        Jw = torch.where(revolute, z, torch.zeros_like(z))
        J = q.new_zeros(q.shape[0], 6, kin.robot.dof)
        J[:, :, jq] = torch.cat([Jv, Jw], -1).transpose(1, 2)
        J = J * weight[None, :, None]
        e = err(q, F)  # (the frames of this very q: one FK per iteration)
        JJt = J @ J.transpose(1, 2) + damping * eye
        dq = (J.transpose(1, 2) @ torch.linalg.solve(JJt, e[..., None]))[..., 0]
        q = kin.clamp(q + dq)
    e = err(q)
    return q, e[:, :3].norm(dim=-1) + e[:, 3:].norm(dim=-1)


def numerical_ik(model: RobotModel, T_world_tcp: np.ndarray, n_seeds: int, rng: np.random.Generator,
                 tol_m: float = 1e-4, tol_deg: float = 0.05) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """IK of an arm without an analytic solver, for TCP poses (P, 4, 4) (or one, (4, 4)) at once:
    :func:`dls_ik` from the robot's neutral configuration and ``n_seeds − 1`` seeds drawn uniformly
    within its limits (``rng``), all poses in one batch -> (solutions (K, dof) that reach their
    pose within ``tol_m`` and ``tol_deg``, the pose index (K,) of each)."""
    import torch

    robot, kin = model.robot, model.kin
    T = np.asarray(T_world_tcp, dtype=np.float64).reshape(-1, 4, 4)
    n = max(int(n_seeds), 1)
    seeds = np.concatenate([np.broadcast_to(robot.neutral, (len(T), 1, robot.dof)),
                            rng.uniform(robot.lower, robot.upper, (len(T), n - 1, robot.dof))], 1)  # fmt: skip
    pose = np.repeat(np.arange(len(T)), n)
    q, _ = dls_ik(kin, torch.as_tensor(T[pose], dtype=kin.dtype), torch.as_tensor(seeds.reshape(-1, robot.dof),
                  dtype=kin.dtype), iters=150)  # fmt: skip
    q = q.double().cpu().numpy()
    F = model.frames(torch.as_tensor(q, dtype=model.dtype))
    Tq = model.tcp(F).detach().double().cpu().numpy()
    pos = np.linalg.norm(Tq[:, :3, 3] - T[pose, :3, 3], axis=1)
    rot = rotation_angle_between_np(Tq[:, :3, :3], T[pose, :3, :3])
    ok = (pos < tol_m) & (np.degrees(rot) < tol_deg)
    return q[ok], pose[ok]


def tcp_pose_errors(model: RobotModel, q: np.ndarray, T_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q (N,dof) -> TCP position error (N,) in m and rotation error (N,) in degrees w.r.t. T_target (4,4)."""
    import torch

    with torch.no_grad():
        T = model.tcp(model.frames(torch.as_tensor(np.atleast_2d(q), dtype=torch.float64).to(model.dtype)))
    T = T.double().cpu().numpy()
    pos = np.linalg.norm(T[:, :3, 3] - T_target[:3, 3], axis=1)
    rot = np.degrees(rotation_angle_between_np(T[:, :3, :3], T_target[None, :3, :3]))
    return pos, rot


def collision_free_goals(
    model: RobotModel,
    T_target: np.ndarray,
    start: np.ndarray,
    valid_many: Callable[[np.ndarray], np.ndarray],
    *,
    n_goals: int = 1,
    n_q7: int = 16,
    separation: float = 0.2,
    position_tolerance: float = POSITION_TOLERANCE_M,
    rotation_tolerance_deg: float = ORIENTATION_TOLERANCE_DEG,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, str]:
    """Up to ``n_goals`` collision-free configurations (G,dof) whose TCP reaches ``T_target``,
    nearest to ``start`` (L1) first and pairwise more than ``separation`` rad apart (max-abs).

    ``valid_many(q (N,dof)) -> bool (N,)`` is the collision test (e.g. a scene's
    :class:`~elmp.robot.sphere_checker.SphereChecker`). The robot's analytic IK (:func:`analytic_ik`;
    the Panda's frankik, over ``n_q7`` values of q7 plus the start's) comes first; when it yields
    nothing valid (or the arm has none), damped least squares from the start and 4·n_goals − 1 random seeds, keeping
    solutions within a fifth of the tolerances. Returns the goals and their source:
    ``"analytic"``, ``"dls"`` or ``"none"`` (G = 0)."""
    import torch

    robot = model.robot
    start = np.asarray(start, dtype=np.float64)
    T_target = np.asarray(T_target, dtype=np.float64)
    rng = rng if rng is not None else np.random.default_rng(0)
    source = "analytic"
    sols = np.zeros((0, robot.dof))
    if robot.analytic_ik is not None:
        free = np.concatenate([[start[robot.ik_free_joint]], free_joint_samples(robot, n_q7)])
        sols = analytic_ik(robot, T_target, free)
    if len(sols):
        sols = sols[valid_many(sols)]
    if not len(sols):
        source = "dls"
        n = 4 * n_goals
        q0 = np.concatenate([start[None], rng.uniform(robot.lower, robot.upper, (n - 1, robot.dof))])
        kin = model.kin
        q, _ = dls_ik(
            kin,
            torch.as_tensor(T_target, dtype=kin.dtype, device=model.device).expand(n, 4, 4),
            torch.as_tensor(q0, dtype=kin.dtype, device=model.device),
            iters=150,
        )
        q = q.double().cpu().numpy()
        pos, rot = tcp_pose_errors(model, q, T_target)
        sols = q[(pos < 0.2 * position_tolerance) & (rot < 0.2 * rotation_tolerance_deg)]
        if len(sols):
            sols = sols[valid_many(sols)]
    if not len(sols):
        return np.zeros((0, robot.dof)), "none"
    sols = sols[np.argsort(np.abs(sols - start).sum(1))]
    keep: list[np.ndarray] = []
    for s_ in sols:
        if all(np.abs(s_ - k).max() > separation for k in keep):
            keep.append(s_)
        if len(keep) == n_goals:
            break
    return np.array(keep), source
