"""Cover balls: they contain the whole convex polytope (vertices, random interior and surface
points), they are tighter than one bounding ball, and a box is covered exactly in slabs."""

import numpy as np
import pytest

from elmp.geometry.cover import ball_of, convex_cover


def _inside(points, centres, radii):
    d = np.linalg.norm(points[:, None] - centres[None], axis=-1) - radii[None]
    return (d <= 1e-12).any(axis=1)


def _remap(h):
    order = {v: i for i, v in enumerate(h.vertices)}
    return np.vectorize(order.get)(h.simplices)


def test_ball_of_contains_its_points():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p = rng.normal(size=(int(rng.integers(1, 50)), 3))
        c, r = ball_of(p)
        assert (np.linalg.norm(p - c, axis=1) <= r + 1e-12).all()


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_cover_contains_the_whole_polytope(k):
    rng = np.random.default_rng(k)
    for _ in range(10):
        from scipy.spatial import ConvexHull

        pts = rng.normal(size=(40, 3)) * np.array([0.3, 0.08, 0.05])
        h = ConvexHull(pts)
        V, F = pts[h.vertices], _remap(h)
        C, R = convex_cover(V, F, k)
        assert C.shape == (k, 3) and R.shape == (k,)
        # vertices, random convex combinations (interior) and points on the faces
        w = rng.dirichlet(np.ones(len(V)) * 0.2, size=3000)
        tri = F[rng.integers(len(F), size=3000)]
        bw = rng.dirichlet(np.ones(3), size=3000)
        surf = np.einsum("nk,nki->ni", bw, V[tri])
        for x in (V, w @ V, surf):
            assert _inside(x, C, R).all()


def test_the_panda_link_covers_contain_their_hulls():
    """The covers the continuous check uses (3 balls per link, as cached) contain each link hull's
    vertices and random points of its interior and faces."""
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.robot.spheres import link_hulls
    from elmp.robot.swept import COVER_BALLS, _link_covers

    m = mesh_checker()
    centres, radii = _link_covers(m.robot, m.links, COVER_BALLS)
    hulls = link_hulls(m.robot)
    rng = np.random.default_rng(0)
    for b, name in enumerate(m.links):
        V, F, _ = hulls[name]
        w = rng.dirichlet(np.ones(len(V)) * 0.1, size=4000)
        tri = F[rng.integers(len(F), size=4000)]
        surf = np.einsum("nk,nki->ni", rng.dirichlet(np.ones(3), size=4000), V[tri])
        for x in (V, w @ V, surf):
            assert _inside(x, centres[b], radii[b]).all(), name


def test_cover_is_tighter_than_one_ball():
    from elmp.robot.description import default_robot
    from elmp.robot.spheres import link_hulls

    for name, (V, F, _) in link_hulls(default_robot()).items():
        r1 = convex_cover(V, F, 1)[1].max()
        r3 = convex_cover(V, F, 3)[1].max()
        assert r3 < 0.95 * r1, name


def test_a_box_in_slabs():
    # a 0.6 x 0.1 x 0.1 box in 3 slabs: each slab is 0.2 x 0.1 x 0.1, its ball the slab's half-diagonal
    h = np.array([0.3, 0.05, 0.05])
    V = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    from scipy.spatial import ConvexHull

    hull = ConvexHull(V)
    C, R = convex_cover(V[hull.vertices], _remap(hull), 3)
    np.testing.assert_allclose(np.sort(np.abs(C[:, 0])), [0.0, 0.2, 0.2], atol=1e-9)
    np.testing.assert_allclose(R, np.linalg.norm([0.1, 0.05, 0.05]), rtol=1e-6)
