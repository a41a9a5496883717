"""Rigid transforms in numpy (file boundary, sampling); the batched torch ones live with FK.

Conventions, stated once for the whole package:
- quaternions are ``(w, x, y, z)`` and unit-norm;
- a homogeneous transform ``T_a_b`` maps coordinates in frame ``b`` to frame ``a``;
- functions take leading batch dimensions ``(..., )`` and never reshape them.
"""

from __future__ import annotations

import numpy as np


def quat_to_matrix_np(q) -> np.ndarray:
    """(4,) or (N,4) wxyz quaternion -> (3,3) or (N,3,3) rotation matrix. Normalises the input."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat_np(R) -> np.ndarray:
    """(3,3) or (..., 3,3) rotation -> wxyz quaternion with w >= 0 (Shepperd's method: per matrix,
    the largest of 4w², 4x², 4y², 4z² is computed from the diagonal and the rest from the
    off-diagonal sums, so no branch divides by a small number). numpy only: scipy's Rotation
    gives the same (tested) but costs half a second to import."""
    R = np.asarray(R, dtype=np.float64)
    m = R.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)  # Shepperd: the largest picks the case
    k = np.argmax(cand, axis=1)
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s21, s02, s10 = m[:, 2, 1] + m[:, 1, 2], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 0] + m[:, 0, 1]
    r = 2.0 * np.sqrt(
        np.maximum(1.0 + np.choose(k, [tr, 2 * m[:, 0, 0] - tr, 2 * m[:, 1, 1] - tr, 2 * m[:, 2, 2] - tr]), 0.0)
    )  # 4 |largest component|
    # rows: the quaternion (w, x, y, z) · r for each case of the largest component
    q = np.choose(k[:, None], [np.stack(c, axis=1) for c in (
        (r * r / 4, d21, d02, d10),   # w
        (d21, r * r / 4, s10, s02),   # x
        (d02, s10, r * r / 4, s21),   # y
        (d10, s02, s21, r * r / 4),   # z
    )]) / r[:, None]  # fmt: skip
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def pose_to_matrix_np(position, quaternion) -> np.ndarray:
    """position (3,), wxyz quaternion (4,) -> T (4,4)."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix_np(quaternion)
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    return T


def matrix_to_pose_np(T) -> tuple[np.ndarray, np.ndarray]:
    """T (4,4) -> (position (3,), wxyz quaternion (4,))."""
    T = np.asarray(T, dtype=np.float64)
    return T[:3, 3].copy(), matrix_to_quat_np(T[:3, :3])


def rpy_to_matrix_np(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF convention: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def axis_angle_to_matrix_np(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def invert_transform_np(T) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    out = np.zeros_like(T)
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def transform_points_np(T, points) -> np.ndarray:
    """T (4,4), points (N,3) -> (N,3)."""
    T = np.asarray(T, dtype=np.float64)
    return np.asarray(points) @ T[:3, :3].T + T[:3, 3]


def rotation_angle_between_np(R_a, R_b) -> np.ndarray:
    """Geodesic angle (rad) between rotations; works batched on (...,3,3). From both the cosine
    (the trace) and the sine (the skew part) with ``atan2``: accurate to rounding at every angle,
    where ``arccos`` of the trace alone loses half the digits near 0 (1e-8 rad for equal inputs)."""
    R = np.einsum("...ji,...jk->...ik", R_a, R_b)
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return np.arctan2(0.5 * np.linalg.norm(v, axis=-1), c)
