"""Forward kinematics compiled with numba: float64, one configuration or a batch, no torch.

The planning checker (:mod:`elmp.robot.sphere_checker`), the mesh checker and problem sampling call FK
per state from numpy; this keeps them free of the torch import (seconds at start-up) and of a
tensor call's overhead. It computes the chain of :class:`~elmp.robot.description.RobotDescription`
exactly as :class:`elmp.robot.kinematics.Kinematics` does (held joints folded into the origins;
tested against it to 1e-12).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from elmp.geometry.compiled import _NJ
from elmp.robot.description import FIXED, PRISMATIC, RobotDescription


@_NJ
def _mul4(A, B, out):
    """out = A @ B for rigid 4x4 transforms (last row 0 0 0 1), without BLAS call overhead."""
    for r in range(3):
        a0, a1, a2, a3 = A[r, 0], A[r, 1], A[r, 2], A[r, 3]
        for k in range(4):
            out[r, k] = a0 * B[0, k] + a1 * B[1, k] + a2 * B[2, k]
        out[r, 3] += a3
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@_NJ
def _fk(q, origin, parent, jidx, axis, jtype):
    """q (dof,) -> frames (F,4,4); the compiled chain of RobotDescription (held joints folded)."""
    F = origin.shape[0]
    out = np.empty((F, 4, 4))
    J = np.zeros((4, 4))
    base = np.empty((4, 4))
    for i in range(F):
        if parent[i] < 0:
            base[:, :] = origin[i]
        else:
            _mul4(out[parent[i]], origin[i], base)
        k = jidx[i]
        if k < 0:
            out[i] = base
            continue
        th = q[k]
        ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
        J[:, :] = 0.0
        J[3, 3] = 1.0
        if jtype[i] == 2:  # prismatic
            J[0, 0] = J[1, 1] = J[2, 2] = 1.0
            J[0, 3], J[1, 3], J[2, 3] = th * ax, th * ay, th * az
        else:
            c, s = math.cos(th), math.sin(th)
            t = 1.0 - c
            J[0, 0], J[0, 1], J[0, 2] = t * ax * ax + c, t * ax * ay - s * az, t * ax * az + s * ay
            J[1, 0], J[1, 1], J[1, 2] = t * ax * ay + s * az, t * ay * ay + c, t * ay * az - s * ax
            J[2, 0], J[2, 1], J[2, 2] = t * ax * az - s * ay, t * ay * az + s * ax, t * az * az + c
        _mul4(base, J, out[i])
    return out


@lru_cache(maxsize=8)
def kin_arrays(robot: RobotDescription) -> tuple:
    """The compiled chain as numba-ready arrays, held joints (e.g. fingers) folded into origins."""
    origin = np.array(robot.origin, dtype=np.float64)
    jidx = np.array(robot.joint_index, dtype=np.int64)
    for i, jt in enumerate(robot.joint_type):
        if jt != FIXED and jidx[i] < 0:
            J = np.eye(4)
            if jt == PRISMATIC:
                J[:3, 3] = robot.fixed_value[i] * robot.axis[i]
            else:
                from elmp.geometry.transforms import axis_angle_to_matrix_np

                J[:3, :3] = axis_angle_to_matrix_np(robot.axis[i], robot.fixed_value[i])
            origin[i] = origin[i] @ J
    jtype = np.array([2 if t == PRISMATIC else 1 for t in robot.joint_type], dtype=np.int64)
    return (origin, np.array(robot.parent, dtype=np.int64), jidx, np.array(robot.axis, dtype=np.float64), jtype)


@_NJ
def _fk_many(qs, origin, parent, jidx, axis, jtype):
    out = np.empty((qs.shape[0], origin.shape[0], 4, 4))
    for n in range(qs.shape[0]):
        out[n] = _fk(qs[n], origin, parent, jidx, axis, jtype)
    return out


def fk_frames(robot: RobotDescription, qs) -> np.ndarray:
    """Configurations (N, dof) or (dof,) -> world transforms of every frame, (N, F, 4, 4) float64."""
    qs = np.ascontiguousarray(np.atleast_2d(np.asarray(qs, dtype=np.float64)))
    if qs.ndim != 2 or qs.shape[1] != robot.dof:
        raise ValueError(f"configurations must be (N, {robot.dof}), got {qs.shape}")
    return _fk_many(qs, *kin_arrays(robot))


@_NJ
def _fk_errors(qs, origin, parent, jidx, axis, jtype, tcp, targets):
    out = np.empty((qs.shape[0], origin.shape[0], 4, 4))
    dp = np.empty(qs.shape[0])
    dr = np.empty(qs.shape[0])
    for n in range(qs.shape[0]):
        F = _fk(qs[n], origin, parent, jidx, axis, jtype)
        out[n] = F
        T, G = F[tcp], targets[n]
        e = 0.0
        for a in range(3):
            e += (T[a, 3] - G[a, 3]) ** 2
        dp[n] = np.sqrt(e)
        R = np.empty((3, 3))  # T_Rᵀ G_R
        for i in range(3):
            for k in range(3):
                R[i, k] = T[0, i] * G[0, k] + T[1, i] * G[1, k] + T[2, i] * G[2, k]
        c = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
        v0, v1, v2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
        dr[n] = np.rad2deg(np.arctan2(0.5 * np.sqrt(v0 * v0 + v1 * v1 + v2 * v2), c))
    return out, dp, dr


def fk_tcp_errors(robot: RobotDescription, qs, tcp: int, targets) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`fk_frames` of ``qs`` (N, dof) and, in the same compiled call, the TCP's (frame
    ``tcp``) position error (N,) m and geodesic rotation error (N,) degrees from ``targets`` (N,4,4)
    — the rollout's stopping test (the angle as
    :func:`~elmp.geometry.transforms.rotation_angle_between_np`: atan2 of the skew part and the trace)."""
    qs = np.ascontiguousarray(np.atleast_2d(np.asarray(qs, dtype=np.float64)))
    if qs.ndim != 2 or qs.shape[1] != robot.dof:
        raise ValueError(f"configurations must be (N, {robot.dof}), got {qs.shape}")
    return _fk_errors(qs, *kin_arrays(robot), int(tcp), np.ascontiguousarray(targets, dtype=np.float64))


@_NJ
def _centres(frames, sph_frame, sph_local):
    """frames (F,4,4) of one configuration -> world centres (M,3) of spheres at ``sph_local`` (M,3)
    in the frames ``sph_frame`` (M,)."""
    M = sph_frame.shape[0]
    c = np.empty((M, 3))
    for m in range(M):
        T = frames[sph_frame[m]]
        x, y, z = sph_local[m, 0], sph_local[m, 1], sph_local[m, 2]
        for a in range(3):
            c[m, a] = T[a, 0] * x + T[a, 1] * y + T[a, 2] * z + T[a, 3]
    return c


@_NJ
def _centres_many(F, sph_frame, local):
    out = np.empty((F.shape[0], sph_frame.shape[0], 3))
    for b in range(F.shape[0]):
        out[b] = _centres(F[b], sph_frame, local[b])
    return out


@_NJ
def _points_jt(F, parent, jidx, axis, jtype, frame, points, forces, dof):
    """Σ_i J_i(q)ᵀ f_i for one configuration: F (nF,4,4) its frames (:func:`fk_frames`), points
    (M,3) world positions attached to the frames ``frame`` (M,), forces (M,3) -> (dof,). J_i is
    the point's positional Jacobian: for every joint frame a on its chain, ``z_a × (x − o_a)``
    (revolute) or ``z_a`` (prismatic), z_a = R_a · axis_a, o_a its origin (the rotation of
    :func:`_fk` is applied after the frame's origin, so frame a's axis and origin are the joint's)."""
    g = np.zeros(dof)
    for i in range(points.shape[0]):
        fx, fy, fz = forces[i, 0], forces[i, 1], forces[i, 2]
        if fx == 0.0 and fy == 0.0 and fz == 0.0:
            continue
        a = frame[i]
        while a >= 0:
            k = jidx[a]
            if k >= 0:
                R = F[a]
                zx = R[0, 0] * axis[a, 0] + R[0, 1] * axis[a, 1] + R[0, 2] * axis[a, 2]
                zy = R[1, 0] * axis[a, 0] + R[1, 1] * axis[a, 1] + R[1, 2] * axis[a, 2]
                zz = R[2, 0] * axis[a, 0] + R[2, 1] * axis[a, 1] + R[2, 2] * axis[a, 2]
                if jtype[a] == 2:
                    g[k] += fx * zx + fy * zy + fz * zz
                else:
                    rx, ry, rz = points[i, 0] - R[0, 3], points[i, 1] - R[1, 3], points[i, 2] - R[2, 3]
                    g[k] += fx * (zy * rz - zz * ry) + fy * (zz * rx - zx * rz) + fz * (zx * ry - zy * rx)
            a = parent[a]
    return g


def points_jacobian_t(robot: RobotDescription, frames: np.ndarray, frame, points: np.ndarray,
                      forces: np.ndarray) -> np.ndarray:  # fmt: skip
    """``Σ_i J_i(q)ᵀ f_i`` per configuration: frames (B,F,4,4) from :func:`fk_frames`, points
    (B,M,3) world positions fixed in the frames ``frame`` (M,), forces (B,M,3) -> (B, dof): the
    gradient in q of ``Σ_i f_i · x_i(q)`` (tested against autograd through the tensor FK)."""
    _, parent, jidx, axis, jtype = kin_arrays(robot)
    frame = np.asarray(frame, dtype=np.int64)
    out = np.empty((len(frames), robot.dof))
    for b in range(len(frames)):
        out[b] = _points_jt(frames[b], parent, jidx, axis, jtype, frame, points[b], forces[b], robot.dof)
    return out


def sphere_layout(frame, centres, tcp: int, tool: np.ndarray | None = None, rows: int = 1) -> tuple:
    """The spheres of :meth:`elmp.robot.model.RobotModel.all_spheres` as :func:`frame_points` takes
    them: robot spheres at ``centres`` (M, 3) in the frames ``frame`` (M,), then the tool's (rows,
    Mt, 3+) in the frame ``tcp`` -> (frame (M+Mt,) int64, local centres (rows, M+Mt, 3) float64)."""
    local = np.broadcast_to(np.asarray(centres, dtype=np.float64), (rows, *np.shape(centres)))
    sph_frame = np.asarray(frame, dtype=np.int64)
    if tool is not None:
        local = np.concatenate([local, np.asarray(tool, dtype=np.float64)[..., :3]], 1)
        sph_frame = np.concatenate([sph_frame, np.full(tool.shape[1], int(tcp), dtype=np.int64)])
    return sph_frame, np.ascontiguousarray(local)


def frame_points(frames: np.ndarray, frame: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World positions (B, M, 3) of points at ``local`` (B, M, 3) in the frames ``frame`` (M,) of
    ``frames`` (B, F, 4, 4) (:func:`fk_frames`); layouts from :func:`sphere_layout`."""
    return _centres_many(np.ascontiguousarray(frames, dtype=np.float64), np.asarray(frame, dtype=np.int64),
                         np.ascontiguousarray(local, dtype=np.float64))  # fmt: skip


def sphere_centres(frames: np.ndarray, frame, centres, tcp: int, tool: np.ndarray | None = None) -> np.ndarray:
    """World centres (B, M[+Mt], 3) of spheres at ``centres`` (M, 3) in the frames ``frame`` (M,)
    of ``frames`` (B, F, 4, 4) (:func:`fk_frames`), then of the tool's (B, Mt, 3+) in the frame
    ``tcp`` — :meth:`elmp.robot.model.RobotModel.all_spheres` without tensors."""
    return frame_points(frames, *sphere_layout(frame, centres, tcp, tool, len(frames)))


__all__ = [
    "fk_frames",
    "fk_tcp_errors",
    "frame_points",
    "kin_arrays",
    "points_jacobian_t",
    "sphere_centres",
    "sphere_layout",
]
