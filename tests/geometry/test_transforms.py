"""Rotation conversions in elmp.geometry.transforms, against scipy's (an independent oracle)."""

import numpy as np
from scipy.spatial.transform import Rotation

from elmp.geometry.transforms import matrix_to_quat_np, quat_to_matrix_np


def _scipy_wxyz(R):
    x = Rotation.from_matrix(R).as_quat()
    q = np.concatenate([x[..., 3:], x[..., :3]], axis=-1)
    return np.where(q[..., :1] < 0, -q, q)


def test_matrix_to_quat_matches_scipy_including_half_turns():
    special = [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]),
               Rotation.from_rotvec([np.pi - 1e-9, 0, 0]).as_matrix(),
               Rotation.from_rotvec([0, 1e-12, 0]).as_matrix(),
               Rotation.from_rotvec(np.pi * np.array([1, 1, 0]) / np.sqrt(2)).as_matrix()]  # fmt: skip
    R = np.concatenate([Rotation.random(5000, random_state=3).as_matrix(), np.stack(special)])
    q = matrix_to_quat_np(R)
    ref = _scipy_wxyz(R)
    same_sign = np.abs(q - ref).max(axis=1)
    either = np.minimum(same_sign, np.abs(q + ref).max(axis=1))  # w = 0: q and -q are the same rotation
    assert either.max() < 1e-12
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)


def test_matrix_to_quat_shapes_and_round_trip():
    R = Rotation.random(6, random_state=0).as_matrix().reshape(2, 3, 3, 3)
    q = matrix_to_quat_np(R)
    assert q.shape == (2, 3, 4) and matrix_to_quat_np(R[0, 0]).shape == (4,)
    np.testing.assert_allclose(quat_to_matrix_np(q[1, 2]), R[1, 2], atol=1e-14)
    np.testing.assert_array_equal(matrix_to_quat_np(np.eye(3)), [1.0, 0, 0, 0])


def test_rotation_angle_between_is_accurate_at_every_angle():
    from elmp.geometry.transforms import rotation_angle_between_np

    rng = np.random.default_rng(5)
    axes = rng.normal(size=(400, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([np.geomspace(1e-12, 1e-2, 100), rng.uniform(0, np.pi, 299), [np.pi]])
    A = Rotation.random(400, random_state=6).as_matrix()
    B = A @ Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    got = rotation_angle_between_np(A, B)
    np.testing.assert_allclose(got, angles, rtol=1e-6, atol=1e-14)
    assert rotation_angle_between_np(A[0], A[0]) < 1e-15
