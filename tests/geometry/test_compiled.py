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


def test_grid_nearest_is_the_exact_nearest_point_within_the_bound():
    """Against brute force: clustered points (a surface patch and a blob), queries inside, near and
    outside the grid, bounds from below the cell size to several cells."""
    from elmp.geometry.compiled import cell_sort, grid_nearest

    rng = np.random.default_rng(4)
    pts = np.vstack([np.c_[rng.uniform(0, 1, (3000, 2)), np.full(3000, 0.4)], rng.normal(0.3, 0.05, (500, 3))])
    for h in (0.03, 0.1, 0.25):
        lo, dims, start, order = cell_sort(pts, h)
        assert np.array_equal(np.sort(order), np.arange(len(pts)))
        sorted_pts = pts[order]
        for ub in (0.02, 0.1, 0.4):
            for x in rng.uniform(-0.5, 1.5, (300, 3)):
                j, d2 = grid_nearest(x[0], x[1], x[2], ub, lo, h, dims, 0, start, sorted_pts)
                e = ((pts - x) ** 2).sum(1)
                if e.min() < ub * ub:
                    assert j >= 0 and d2 == e.min() and np.array_equal(sorted_pts[j], pts[np.argmin(e)])
                else:
                    assert j == -1 and d2 == ub * ub
