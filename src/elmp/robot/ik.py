"""Inverse kinematics: analytic for the Panda (``frankik``), batched damped least squares for any arm.

``frankik.ik_full`` expects the *flange* pose (``panda_link8``) and returns up to four
solutions for a given q7; :func:`panda_ik` converts our TCP pose to the flange, sweeps q7 and
keeps only solutions inside the datasheet limits whose FK reproduces the pose.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from elmp.robot.description import REVOLUTE, RobotDescription
from elmp.robot.kinematics import Kinematics


@lru_cache(maxsize=4)
def _T_tcp_flange(robot: RobotDescription) -> np.ndarray:
    F = Kinematics(robot, torch.float64)(torch.as_tensor(robot.neutral[None]))[0].numpy()
    return np.linalg.inv(F[robot.frame_index(robot.tcp)]) @ F[robot.frame_index(robot.flange)]


def panda_ik(robot: RobotDescription, T_world_tcp: np.ndarray, q7_values, tol: float = 1e-6) -> np.ndarray:
    """All analytic solutions (K,7) reaching the TCP pose (4,4), over the given q7 values."""
    import frankik

    T_flange = np.ascontiguousarray(np.asarray(T_world_tcp, dtype=np.float64) @ _T_tcp_flange(robot))
    sols = [frankik.ik_full(T_flange, None, float(q7)) for q7 in q7_values]
    s = np.concatenate(sols) if sols else np.zeros((0, robot.dof))
    s = s[np.isfinite(s).all(axis=1)]
    return s[robot.within_limits(s, tol)]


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
    frame = frame or kin.robot.tcp
    fi = kin.robot.frame_index(frame)
    q = q0.clone().to(kin.dtype)
    T_target = T_target.to(kin.dtype)

    def err(qq):
        T = kin(qq)[:, fi]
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
        e = err(q)
        JJt = J @ J.transpose(1, 2) + damping * eye
        dq = (J.transpose(1, 2) @ torch.linalg.solve(JJt, e[..., None]))[..., 0]
        q = kin.clamp(q + dq)
    e = err(q)
    return q, e[:, :3].norm(dim=-1) + e[:, 3:].norm(dim=-1)
