import numpy as np

from elmp.geometry.compiled import hidden_free, scene_arrays
from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.geometry.transforms import matrix_to_quat_np, rpy_to_matrix_np

Q = tuple(matrix_to_quat_np(rpy_to_matrix_np(0.4, 0.1, -0.6)).tolist())


def test_hidden_free_equals_the_exact_numpy_sdfs():
    rng = np.random.default_rng(0)
    prims = [
        Box((0.1, 0.0, 0.2), Q, (0.1, 0.2, 0.05)),
        Cylinder((0.0, 0.1, 0.25), Q, 0.08, 0.3),
        Sphere((0.2, 0.1, 0.2), (1.0, 0, 0, 0), 0.1),
        Box((-0.1, 0.0, 0.1), (1.0, 0, 0, 0), (0.05, 0.05, 0.3)),
    ]
    pts = rng.uniform(-0.3, 0.5, (20000, 3))
    ref = np.all([p.sdf(pts) > -1e-3 for p in prims], axis=0)
    got = hidden_free(pts, scene_arrays(prims))
    np.testing.assert_array_equal(got, ref)
    assert 0.01 < 1 - ref.mean() < 0.9  # both kinds of point occur
    assert hidden_free(pts, scene_arrays([])).all()
