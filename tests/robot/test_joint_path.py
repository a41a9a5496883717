"""The executed joint path: the same spline TOPP-RA times, exact joint variations, step bounds."""

import numpy as np
import pytest

from elmp.errors import InputError
from elmp.robot.joint_path import JointPath, bound_steps, chord_parameter


def _walk(n, seed=1, scale=0.2):
    return np.cumsum(np.random.default_rng(seed).normal(0, scale, (n, 7)), axis=0)


def test_spline_is_toppras_path_and_passes_every_waypoint():
    import toppra

    q = _walk(12)
    path = JointPath(q, "spline")
    s = chord_parameter(q)
    theirs = toppra.SplineInterpolator(s, q, bc_type="clamped")
    ss = np.linspace(0, 1, 777)
    np.testing.assert_allclose(path(ss), theirs(ss), atol=1e-12)
    np.testing.assert_allclose(path(s), q, atol=1e-12)
    np.testing.assert_allclose(path.evaluate(np.arange(11), s[:-1]), q[:-1], atol=1e-12)


def test_linear_path_is_the_polyline():
    q = _walk(5)
    path = JointPath(q, "linear")
    s = chord_parameter(q)
    m = 0.5 * (s[1] + s[2])
    np.testing.assert_allclose(path([m])[0], 0.5 * (q[1] + q[2]), atol=1e-12)


@pytest.mark.parametrize("kind", ["spline", "linear"])
def test_variation_is_the_exact_total_variation(kind):
    q = _walk(9, seed=3, scale=0.4)
    path = JointPath(q, kind)
    rng = np.random.default_rng(0)
    for _ in range(20):
        i = int(rng.integers(path.n_pieces))
        a, b = np.sort(rng.uniform(path.knots[i], path.knots[i + 1], 2))
        dense = path.evaluate(np.full(20001, i), np.linspace(a, b, 20001))
        np.testing.assert_allclose(path.variation([i], [a], [b])[0], np.abs(np.diff(dense, axis=0)).sum(0),
                                   rtol=1e-6, atol=1e-12)  # fmt: skip


def test_repeats_are_one_waypoint_and_pieces_map_back():
    q = _walk(4)
    q = np.concatenate([q[:1], q[:1], q[1:3], q[2:3], q[2:3], q[3:]])  # 0 0 1 2 2 2 3
    path = JointPath(q)
    assert path.n_pieces == 3
    assert path.waypoint_of_piece.tolist() == [1, 2, 5]
    one = JointPath(np.repeat(q[:1], 3, axis=0))
    assert one.n_pieces == 0
    np.testing.assert_array_equal(one([0.3, 0.9]), np.repeat(q[:1], 2, axis=0))


def test_bad_paths_name_their_field():
    with pytest.raises(InputError) as e:
        JointPath(np.zeros((2, 7)), "bezier")
    assert e.value.field == "path_kind"
    with pytest.raises(InputError):
        JointPath(np.full((2, 7), np.nan))


def test_bound_steps_splits_only_long_steps_and_keeps_the_originals():
    q = np.zeros((4, 7))
    q[1, 0], q[2, 0], q[3, 0] = 0.05, 0.55, 0.56  # steps 0.05, 0.5, 0.01
    out, index = bound_steps(q, 0.1)
    assert index.tolist() == [0, 1, 6, 7]
    np.testing.assert_array_equal(out[index], q)
    assert np.abs(np.diff(out, axis=0)).max() <= 0.1 + 1e-12
    same, idx = bound_steps(q[:2], 0.1)
    np.testing.assert_array_equal(same, q[:2])
    with pytest.raises(InputError) as e:
        bound_steps(q, 0.0)
    assert e.value.field == "max_joint_step"
