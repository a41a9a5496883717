"""The procedural tool generator: determinism, variety, validity and a plausible grasp."""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest

from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder, primitive_from_dict
from elmp.tools import TOOL_FAMILIES, Tool, make_tool, sample_tool, tool_extent, tool_reach

SEEDS = range(30)

# The grasp, in the TCP frame, as the gripper sees it (independent of the generator's constants).
PALM_HALF_X, PALM_HALF_Y, PALM_Z_MIN = 0.035, 0.11, -0.04  # keep-out: |x|<., |y|<., z<.
PAD_HALF_X, PAD_Z = 0.01, (-0.045, 0.01)  # where the finger pads are
GAP_HALF_Y = 0.035  # the tool's half width between the fingers
MAX_EXTENT = 0.35


@cache
def tool(family: str, seed: int) -> Tool:
    return make_tool(f"{family}-{seed}")


def surface_samples(t: Tool, n: int = 2000, seed: int = 0) -> np.ndarray:
    """Points on the surface of every primitive (hidden ones too: a keep-out holds inside as well)."""
    rng = np.random.default_rng(seed)
    return np.concatenate([p.sample_surface(n, rng) for p in t.primitives])


def grasp_violations(t: Tool) -> list[str]:
    """What is wrong with the grasp of t: [] for a plausible one.

    The lowest point of a convex primitive inside the (vertical) palm column, and its widest
    point in y inside the finger slab, both lie on its surface, so surface samples suffice.
    """
    out = []
    if not t.sdf(np.zeros((1, 3)))[0] < 0:
        out.append("the TCP is not inside the tool")
    p = surface_samples(t)
    palm = (np.abs(p[:, 0]) < PALM_HALF_X) & (np.abs(p[:, 1]) < PALM_HALF_Y)
    if palm.any() and p[palm, 2].min() < PALM_Z_MIN:
        out.append(f"reaches into the palm: z = {p[palm, 2].min():.4f}")
    fingers = (np.abs(p[:, 0]) <= PAD_HALF_X) & (p[:, 2] >= PAD_Z[0]) & (p[:, 2] <= PAD_Z[1])
    if not fingers.any():
        out.append("nothing between the finger pads")
    elif np.abs(p[fingers, 1]).max() > GAP_HALF_Y:
        out.append(f"too wide between the fingers: |y| = {np.abs(p[fingers, 1]).max():.4f}")
    return out


def mesh_diameter(t: Tool) -> float:
    v = t.mesh().vertices
    return float(np.linalg.norm(v[:, None, :] - v[None, :, :], axis=-1).max())


# ----------------------------------------------------------------------------- determinism, variety


def test_at_least_six_families():
    assert len(TOOL_FAMILIES) >= 6 and len(set(TOOL_FAMILIES)) == len(TOOL_FAMILIES)
    assert {"wrench", "hammer", "screwdriver", "lbracket", "rod", "box"} <= set(TOOL_FAMILIES)
    assert all("-" not in f for f in TOOL_FAMILIES)


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_deterministic_per_seed(family):
    for s in SEEDS:
        t = tool(family, s)
        assert t.name == f"{family}-{s}" and t.family == family and t.params["seed"] == s
        again = make_tool(f"{family}-{s}")
        assert again == t and again.params == t.params
        sampled = sample_tool(np.random.default_rng(s), family)
        assert sampled == t and sampled.params == t.params


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_dimensions_vary_across_seeds(family):
    tools = [tool(family, s) for s in SEEDS]
    assert len({t.primitives for t in tools}) == len(tools)
    keys = {k for t in tools for k, v in t.params.items() if isinstance(v, float) and k != "shift"}
    assert len(keys) >= 3, keys
    for k in keys:
        values = [t.params[k] for t in tools if k in t.params]
        if len(values) >= 3:  # continuous (drawn, then rounded to 1 µm): hardly ever repeats
            assert len(set(values)) >= 0.8 * len(values) and np.std(values) > 0, (k, values)
    tilts = np.array([t.params["tilt_deg"] for t in tools])
    assert np.all(np.abs(tilts) <= 15.0) and tilts.std() > 3.0
    # the sizes seen by the geometry vary too, not just the recorded parameters
    sizes = np.array([t.bounding_box[1] for t in tools])
    assert np.all(sizes.std(axis=0) > 5e-4)


def test_sample_tool_families_and_names():
    rng = np.random.default_rng(123)
    tools = [sample_tool(rng) for _ in range(200)]
    counts = {f: sum(t.family == f for t in tools) for f in TOOL_FAMILIES}
    assert all(c >= 10 for c in counts.values()), counts  # uniform over families
    for t in tools[:20]:  # a used generator: the name still rebuilds the tool
        assert t.name.startswith(f"{t.family}-")
        assert make_tool(t.name) == t
    # the same generator state gives the same tools; the generator advances
    first = sample_tool(np.random.default_rng(5))
    assert sample_tool(np.random.default_rng(5)) == first and make_tool(first.name) == first
    rng = np.random.default_rng(5)
    a, b = sample_tool(rng, "hammer"), sample_tool(rng, "hammer")
    assert a == make_tool("hammer-5") and b != a and make_tool(b.name) == b


# ----------------------------------------------------------------------------- validity


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_primitives_valid(family):
    for s in SEEDS:
        t = tool(family, s)
        assert 1 <= len(t.primitives) <= 8
        for p in t.primitives:
            assert isinstance(p, (Box, Cylinder)) and not p.is_padding and p.name
            assert np.all(np.isfinite(p.center)) and np.isclose(np.linalg.norm(p.quaternion), 1.0, atol=1e-12)
            sizes = p.half_extents if isinstance(p, Box) else (p.radius, p.height / 2)
            assert min(sizes) >= 0.001 and max(sizes) <= MAX_EXTENT / 2
            assert primitive_from_dict(json.loads(json.dumps(p.to_dict())), "p") == p


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_grasp_is_plausible(family):
    for s in SEEDS:
        t = tool(family, s)
        assert grasp_violations(t) == [], t.name


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_extent_and_reach(family):
    for s in SEEDS:
        t = tool(family, s)
        d = mesh_diameter(t)
        assert d <= MAX_EXTENT and 0.04 <= d
        assert d - 1e-9 <= tool_extent(t) <= d + 1e-3
        top = float(t.mesh().vertices[:, 2].max())
        r = tool_reach(t)
        assert r >= 0.0 and max(top, 0.0) - 1e-9 <= r <= max(top, 0.0) + 1e-3
        assert surface_samples(t)[:, 2].max() <= r + 1e-9


def test_reach_of_a_tool_behind_the_tcp_is_zero():
    t = Tool("t", (Box((0.0, 0.0, -0.02), (1.0, 0.0, 0.0, 0.0), (0.01, 0.01, 0.01)),))
    assert tool_reach(t) == 0.0
    t = Tool("t", (Cylinder((0.0, 0.0, 0.1), (1.0, 0.0, 0.0, 0.0), 0.01, 0.1),))
    assert tool_reach(t) == pytest.approx(0.15)


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_dict_round_trip(family):
    for s in SEEDS:
        t = tool(family, s)
        d = json.loads(json.dumps(t.to_dict()))
        assert d["name"] == t.name and d["family"] == family
        back = Tool.from_dict(d)
        assert back == t and back.params == t.params and back.family == family
        assert back.to_dict() == d


# ----------------------------------------------------------------------------- errors


BAD_NAMES = ["banana-3", "wrench", "wrench-", "wrench-x", "wrench--1", "wrench-1.5", "-3", "", "Wrench-3", "wrench-²"]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_bad_names(name):
    with pytest.raises(InputError) as e:
        make_tool(name)
    assert e.value.field == "tool"
    assert "wrench" in str(e.value) or "seed" in str(e.value)


def test_unknown_family_lists_known_ones():
    with pytest.raises(InputError) as e:
        make_tool("banana-3")
    assert all(f in str(e.value) for f in TOOL_FAMILIES)
    with pytest.raises(InputError) as e:
        sample_tool(np.random.default_rng(0), "banana")
    assert e.value.field == "tool" and "hammer" in str(e.value)


# ----------------------------------------------------------------------------- the checks can fail


def _box_tool(center, half, quat=(1.0, 0.0, 0.0, 0.0)):
    return Tool("bad", (Box(center, quat, half),))


def test_grasp_check_catches_bad_grasps():
    assert grasp_violations(_box_tool((0, 0, 0.05), (0.01, 0.01, 0.08))) == []
    # into the palm
    assert "palm" in " ".join(grasp_violations(_box_tool((0, 0, 0.03), (0.01, 0.01, 0.08))))
    # wider than the finger gap where the fingers are
    assert "wide" in " ".join(grasp_violations(_box_tool((0, 0, 0.05), (0.01, 0.04, 0.08))))
    # not through the TCP
    assert "TCP" in " ".join(grasp_violations(_box_tool((0.05, 0, 0.05), (0.01, 0.01, 0.08))))
    # a tilted wide box whose corner dips into the palm's column
    q = (float(np.cos(0.15)), 0.0, float(np.sin(0.15)), 0.0)
    assert "palm" in " ".join(grasp_violations(_box_tool((0, 0, 0.0), (0.06, 0.02, 0.035), q)))


def test_polytope_min_matches_scipy_linprog():
    """The vertex-enumeration LP used by the grasp checks agrees with HiGHS, infeasible cases included."""
    from scipy.optimize import linprog

    from elmp.tools.generator import _polytope_min

    rng = np.random.default_rng(0)
    n_empty = 0
    for k in range(200):
        A = np.concatenate([rng.normal(size=(8, 3)), np.eye(3), -np.eye(3)])
        b = np.concatenate([rng.uniform(0.1, 1, 8) - rng.uniform(0, 1.5, 8) * (k % 3 == 0), np.full(6, 0.5)])
        obj = rng.normal(size=3)
        ref = linprog(obj, A_ub=A, b_ub=b, bounds=[(None, None)] * 3, method="highs")
        got = _polytope_min(obj, A, b)
        if ref.status == 2:
            n_empty += 1
            assert got is None
        else:
            assert got == pytest.approx(ref.fun, abs=1e-9)
    assert 10 < n_empty < 190
