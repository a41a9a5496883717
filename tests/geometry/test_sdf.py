import numpy as np
import pytest
import torch

from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.geometry.sdf import FAR, box_sdf, cylinder_sdf, pack_scenes, scene_sdf, sphere_sdf
from elmp.geometry.transforms import matrix_to_quat_np, rpy_to_matrix_np, transform_points_np
from elmp.types import Scene

Q45 = tuple(matrix_to_quat_np(rpy_to_matrix_np(0.3, -0.2, 0.7)).tolist())


def test_box_exact_values():
    h = torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    p = torch.tensor(
        [[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.4, 0.6, 0.0], [0.05, 0.0, 0.0], [0.4, 0.6, 0.7]], dtype=torch.float64
    )
    d = box_sdf(p, h)
    np.testing.assert_allclose(
        d.numpy(), [-0.1, 0.4, np.hypot(0.3, 0.4), -0.05, np.sqrt(0.09 + 0.16 + 0.16)], atol=1e-15
    )


def test_cylinder_and_sphere_exact_values():
    r, hh = torch.tensor(0.1, dtype=torch.float64), torch.tensor(0.2, dtype=torch.float64)
    p = torch.tensor(
        [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.5], [0.3, 0.4, 0.6], [0.0, 0.05, 0.19]], dtype=torch.float64
    )
    np.testing.assert_allclose(cylinder_sdf(p, r, hh).numpy(), [-0.1, 0.2, 0.3, np.hypot(0.4, 0.4), -0.01], atol=1e-15)
    np.testing.assert_allclose(
        sphere_sdf(p, torch.tensor(0.1, dtype=torch.float64)).numpy(),
        np.linalg.norm(p.numpy(), axis=1) - 0.1,
        atol=1e-15,
    )


def _scene(rng):
    return Scene(
        (
            Box(tuple(rng.uniform(-0.5, 0.5, 3)), Q45, tuple(rng.uniform(0.05, 0.2, 3))),
            Cylinder(
                tuple(rng.uniform(-0.5, 0.5, 3)), Q45, float(rng.uniform(0.05, 0.2)), float(rng.uniform(0.1, 0.4))
            ),
            Sphere(tuple(rng.uniform(-0.5, 0.5, 3)), (1.0, 0, 0, 0), float(rng.uniform(0.05, 0.2))),
            Box(tuple(rng.uniform(-0.5, 0.5, 3)), (1.0, 0, 0, 0), tuple(rng.uniform(0.05, 0.2, 3))),
        )
    )


def test_batched_scene_sdf_equals_numpy_reference_and_padding_does_not_count():
    rng = np.random.default_rng(0)
    scenes = [_scene(rng) for _ in range(3)] + [Scene((Sphere((0.1, 0, 0), (1.0, 0, 0, 0), 0.2),))]
    packed = pack_scenes(scenes, torch.float64)
    assert packed.box_c.shape[1] == 2 and packed.box_mask[3].sum() == 0  # padded rows
    pts = rng.uniform(-0.8, 0.8, size=(4, 500, 3))
    d = scene_sdf(torch.as_tensor(pts), packed).numpy()
    for b, s in enumerate(scenes):
        np.testing.assert_allclose(d[b], s.sdf(pts[b]), atol=1e-12)


def test_empty_scene_is_far():
    packed = pack_scenes([Scene(())], torch.float64)
    d = scene_sdf(torch.zeros(1, 5, 3, dtype=torch.float64), packed)
    assert torch.all(d == FAR)


def test_zero_size_primitives_are_padding():
    s = Scene((Box((0, 0, 0), (1.0, 0, 0, 0), (0.0, 0.0, 0.0)), Sphere((1.0, 0, 0), (1.0, 0, 0, 0), 0.1)))
    packed = pack_scenes([s], torch.float64)
    d = scene_sdf(torch.zeros(1, 1, 3, dtype=torch.float64), packed)
    assert float(d) == pytest.approx(0.9)


def test_gradcheck_float64():
    rng = np.random.default_rng(1)
    packed = pack_scenes([_scene(rng), _scene(rng)], torch.float64)
    pts = torch.as_tensor(rng.uniform(-0.8, 0.8, size=(2, 16, 3))).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: scene_sdf(x, packed), (pts,))


def test_unit_gradient_outside_and_finite_everywhere():
    rng = np.random.default_rng(2)
    packed = pack_scenes([_scene(rng)], torch.float64)
    pts = torch.as_tensor(rng.uniform(-1.0, 1.0, size=(1, 4000, 3))).requires_grad_(True)
    d = scene_sdf(pts, packed)
    (g,) = torch.autograd.grad(d.sum(), pts)
    assert torch.isfinite(g).all()
    outside = d[0] > 1e-6
    assert outside.sum() > 1000
    np.testing.assert_allclose(g[0][outside].norm(dim=-1).numpy(), 1.0, atol=1e-9)
    # at the exact centre of a box (all |x|-h < 0, norm of zero vector) the gradient is finite
    centre = torch.tensor([[[0.0, 0.0, 0.0]]], dtype=torch.float64, requires_grad=True)
    dc = box_sdf(centre, torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64))
    (gc,) = torch.autograd.grad(dc.sum(), centre)
    assert torch.isfinite(gc).all()


def test_float32_close_to_float64():
    rng = np.random.default_rng(3)
    scenes = [_scene(rng)]
    pts = rng.uniform(-0.8, 0.8, size=(1, 300, 3))
    d64 = scene_sdf(torch.as_tensor(pts), pack_scenes(scenes, torch.float64))
    d32 = scene_sdf(torch.as_tensor(pts, dtype=torch.float32), pack_scenes(scenes, torch.float32))
    np.testing.assert_allclose(d32.double().numpy(), d64.numpy(), atol=1e-6)


def test_shape_errors():
    packed = pack_scenes([Scene(())])
    with pytest.raises(ValueError, match="B, K, 3"):
        scene_sdf(torch.zeros(5, 3), packed)
    with pytest.raises(ValueError, match="2 point rows for 1 scenes"):
        scene_sdf(torch.zeros(2, 5, 3), packed)


def test_boxes_are_sampled_at_once_as_each_box_alone_would_be():
    """The compiled box draw of a union (``_sample_primitives``, also ``Box.sample_surface``): the
    asked count per box, every point on its box, the faces hit in proportion to their areas (χ²)
    and each face covered uniformly."""
    from scipy.stats import chisquare

    from elmp.geometry.primitives import Box, Cylinder, _sample_primitives

    rng = np.random.default_rng(7)
    boxes = [Box((0.1, -0.2, 0.3), (0.9238795, 0.0, 0.3826834, 0.0), (0.05, 0.2, 0.01)),
             Box((0.0, 0.4, 0.1), (1.0, 0.0, 0.0, 0.0), (0.3, 0.1, 0.15))]  # fmt: skip
    cyl = Cylinder((0.5, 0.0, 0.2), (1.0, 0.0, 0.0, 0.0), 0.05, 0.2)
    counts = [30_000, 20_000, 500]
    pts = _sample_primitives([*boxes, cyl], counts, rng)
    assert pts.shape == (50_500, 3)
    for k, (b, n) in enumerate(zip(boxes, counts)):
        mine = pts[sum(counts[:k]) : sum(counts[: k + 1])]
        assert np.abs(b.sdf(mine)).max() < 1e-12
        local = transform_points_np(np.linalg.inv(b.T), mine)
        h = np.asarray(b.half_extents)
        on = np.abs(np.abs(local) - h) < 1e-12  # (n,3): which face plane each point is on
        axis = np.argmax(on, 1)
        sign = np.sign(local[np.arange(n), axis])
        face = 2 * axis + (sign < 0)
        area = np.repeat([h[1] * h[2], h[0] * h[2], h[0] * h[1]], 2)
        observed = np.bincount(face, minlength=6)
        assert chisquare(observed, area / area.sum() * n).pvalue > 1e-3
        # uniform on each face: the in-plane coordinates average to the face centre
        for a in range(3):
            sel = axis == a
            other = [i for i in range(3) if i != a]
            assert np.all(np.abs(local[sel][:, other].mean(0)) < 4 * h[other] / np.sqrt(3 * max(sel.sum(), 1)))
    assert np.abs(cyl.sdf(pts[-500:])).max() < 1e-12


def test_surface_samples_lie_on_the_surface():
    rng = np.random.default_rng(4)
    for prim in _scene(rng).obstacles:
        pts = prim.sample_surface(2000, rng)
        assert np.abs(prim.sdf(pts)).max() < 1e-12
    s = _scene(rng)
    pts = s.sample_surface(3000, rng)
    assert pts.shape == (3000, 3)
    assert np.abs(s.sdf(pts)).max() < 1e-9  # visible surface only: no point inside another primitive
