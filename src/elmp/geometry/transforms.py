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
    """(3,3) or (N,3,3) rotation -> wxyz quaternion with w >= 0 (Shepperd's method via scipy)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=np.float64)
    xyzw = Rotation.from_matrix(R).as_quat()
    q = np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)
    return np.where(q[..., :1] < 0, -q, q)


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
    """Geodesic angle (rad) between rotations; works batched on (...,3,3)."""
    R = np.einsum("...ji,...jk->...ik", R_a, R_b)
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))
