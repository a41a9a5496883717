"""The Tool class: spheres covering the surface, visible surface points, mesh, dict form."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder, sample_union_surface
from elmp.geometry.transforms import quat_to_matrix_np
from elmp.tools import MAX_TOOL_SPHERES, TOOL_FAMILIES, Tool, make_tool

SEEDS = range(10)
COVER_TOL = 0.005


@cache
def tool(family: str, seed: int) -> Tool:
    return make_tool(f"{family}-{seed}")


def distance_to_spheres(points: np.ndarray, spheres: np.ndarray) -> np.ndarray:
    """Distance (N,) of points to the union of spheres (negative inside)."""
    d = np.linalg.norm(points[:, None, :] - spheres[None, :, :3], axis=-1) - spheres[None, :, 3]
    return d.min(axis=1)


def worst_uncovered(t: Tool, spheres: np.ndarray, n: int = 5000) -> float:
    rng = np.random.default_rng(1)
    return max(float(distance_to_spheres(p.sample_surface(n, rng), spheres).max()) for p in t.primitives)


def exact_bounds(prims) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds of a union of boxes and cylinders, from their corners / rims."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for p in prims:
        R, c = quat_to_matrix_np(p.quaternion), np.asarray(p.center)
        if isinstance(p, Box):
            corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
            pts = c + (corners * np.asarray(p.half_extents)) @ R.T
            e_lo, e_hi = pts.min(axis=0), pts.max(axis=0)
        else:
            a = R[:, 2]
            e = np.abs(a) * p.height / 2 + p.radius * np.sqrt(np.clip(1 - a * a, 0, None))
            e_lo, e_hi = c - e, c + e
        lo, hi = np.minimum(lo, e_lo), np.maximum(hi, e_hi)
    return lo, hi


# ----------------------------------------------------------------------------- spheres


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_spheres_cover_the_surface(family):
    for s in SEEDS:
        t = tool(family, s)
        sp = t.spheres
        assert sp.ndim == 2 and sp.shape[1] == 4 and 1 <= len(sp) <= MAX_TOOL_SPHERES
        assert np.all(np.isfinite(sp)) and np.all(sp[:, 3] > 0)
        assert worst_uncovered(t, sp) <= COVER_TOL, t.name


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_sphere_centres_lie_in_the_tool(family):
    for s in SEEDS:
        t = tool(family, s)
        assert np.all(t.sdf(t.spheres[:, :3]) <= COVER_TOL), t.name


def test_coverage_check_can_fail():
    t = tool("hammer", 0)
    shrunk = t.spheres.copy()
    shrunk[:, 3] -= 0.003
    assert worst_uncovered(t, shrunk) > COVER_TOL
    assert worst_uncovered(t, t.spheres[1:]) > COVER_TOL  # a sphere missing


def test_spheres_of_single_primitives():
    box = Tool("b", (Box((0.0, 0.0, 0.05), (1.0, 0.0, 0.0, 0.0), (0.01, 0.02, 0.08)),))
    assert worst_uncovered(box, box.spheres) <= COVER_TOL
    disc = Tool("d", (Cylinder((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 0.05, 0.006),))  # flat: hh << r
    assert len(disc.spheres) <= MAX_TOOL_SPHERES and worst_uncovered(disc, disc.spheres) <= COVER_TOL
    rods = tuple(Box((0.03 * i, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.005, 0.005, 0.1)) for i in range(6))
    many = Tool("m", rods)
    assert len(many.spheres) <= MAX_TOOL_SPHERES  # coarsened to fit the budget
    assert worst_uncovered(many, many.spheres) <= COVER_TOL


# ----------------------------------------------------------------------------- surface points


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_surface_points_are_on_the_visible_surface(family):
    for s in SEEDS:
        t = tool(family, s)
        pts = t.surface_points(1024, seed=s)
        assert pts.shape == (1024, 3) and np.all(np.isfinite(pts))
        d = t.sdf(pts)
        assert np.all(d <= 1e-6)  # none outside
        assert np.all(d >= -1e-3)  # none hidden inside another primitive
        assert np.mean(np.abs(d) < 1e-6) >= 0.95, t.name
        assert np.array_equal(pts, t.surface_points(1024, seed=s))
        assert not np.array_equal(pts, t.surface_points(1024, seed=s + 1))


def test_hidden_points_exist_without_exclusion():
    """The hidden-point check above can fail: overlapping primitives do hide surface."""
    t = tool("hammer", 0)
    pts = sample_union_surface(t.primitives, 4000, np.random.default_rng(0), exclude_inside=False)
    assert np.any(t.sdf(pts) < -1e-3)


def test_surface_points_follow_area():
    big = Box((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.05, 0.05, 0.05))
    small = Box((0.2, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.01, 0.01, 0.01))
    pts = Tool("t", (big, small)).surface_points(20000)
    frac_small = np.mean(pts[:, 0] > 0.15)
    assert frac_small == pytest.approx(small.area / (small.area + big.area), abs=0.01)


# ----------------------------------------------------------------------------- mesh, dict form


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_mesh_bounds_match_primitives(family):
    for s in SEEDS:
        t = tool(family, s)
        m = t.mesh()
        lo, hi = exact_bounds(t.primitives)
        assert np.allclose(m.bounds[0], lo, atol=5e-4) and np.allclose(m.bounds[1], hi, atol=5e-4), t.name
        assert np.all(m.bounds[0] >= lo - 1e-9) and np.all(m.bounds[1] <= hi + 1e-9)  # inscribed
        c, h = t.bounding_box
        assert np.allclose(c - h, m.bounds[0]) and np.allclose(c + h, m.bounds[1])
        assert np.all(t.sdf(m.vertices) <= 1e-6)  # no mesh vertex outside the primitives


def test_tool_errors_and_extras():
    with pytest.raises(InputError):
        Tool("t", ())
    with pytest.raises(InputError):
        Tool.from_dict({"name": "t", "primitives": []})
    with pytest.raises(InputError):
        Tool.from_dict({"primitives": [{"type": "sphere", "center": [0, 0, 0], "radius": 0.01}]})
    ball = {"type": "sphere", "center": [0, 0, 0.1], "radius": 0.01}
    d = {"name": "t", "primitives": [ball], "color": "red"}
    t = Tool.from_dict(d)
    assert t.to_dict()["color"] == "red" and t.family == "" and "family" not in t.to_dict()
    assert hash(t) == hash(Tool.from_dict(t.to_dict()))
