"""The primitives' mesh vertices without trimesh equal trimesh's, bit for bit (the tool box of
every observation comes from them, so the shipped model sees the same numbers)."""

import numpy as np
import pytest

from elmp.geometry.primitives import Box, Cylinder, Sphere, mesh_vertices
from elmp.tools.generator import TOOL_FAMILIES, sample_tool


def _same(p):
    a = np.unique(np.asarray(p.mesh().vertices), axis=0)
    b = np.unique(mesh_vertices(p), axis=0)
    return a.shape == b.shape and np.array_equal(a, b)


@pytest.mark.parametrize("family", TOOL_FAMILIES)
def test_every_tool_primitive_and_the_tool_box_equal_trimesh(family):
    for k in range(25):
        tool = sample_tool(np.random.default_rng(k), family=family)
        assert all(_same(p) for p in tool.primitives)
        lo, hi = tool.mesh().bounds
        c, h = tool.bounding_box
        assert np.array_equal(c, (lo + hi) / 2) and np.array_equal(h, (hi - lo) / 2)


def test_posed_primitives_equal_trimesh_identity_included():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        c = rng.normal(size=3) * 0.3
        for p in (Box(c, q, tuple(rng.uniform(0.01, 0.2, 3))), Cylinder(c, q, float(rng.uniform(0.01, 0.1)),
                  float(rng.uniform(0.02, 0.3))), Sphere(c, q, float(rng.uniform(0.005, 0.1)))):  # fmt: skip
            assert _same(p), p
    for p in (Box((0, 0, 0), (1, 0, 0, 0), (0.1, 0.2, 0.3)), Cylinder((0, 0, 0), (1, 0, 0, 0), 0.05, 0.2),
              Sphere((1e-9, 0, 0), (1, 0, 0, 0), 0.04)):  # fmt: skip
        assert _same(p), p  # (trimesh skips transforms within 1e-8 of the identity; so does mesh_vertices)
