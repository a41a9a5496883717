"""A rigid tool held by the gripper: a union of primitives in the TCP frame.

From its primitives a tool derives everything the pipeline needs, each computed once:
- ``mesh()`` (trimesh) for the mesh-based checker and the viewer;
- ``spheres`` (M,4) ``[x, y, z, r]`` in the TCP frame for losses and planning, covering every
  surface point up to ``SPHERE_TOLERANCE``;
- ``surface_points(n)`` uniform by area on the visible surface, for observations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from elmp.errors import InputError, require_key, require_mapping
from elmp.geometry.primitives import (
    Box,
    Cylinder,
    Primitive,
    Sphere,
    primitive_from_dict,
    sample_union_surface,
)
from elmp.geometry.transforms import transform_points_np

#: every tool surface point lies within this distance of the union of the tool's spheres
SPHERE_TOLERANCE = 0.004
#: spheres per tool are padded to this count when tools are batched
MAX_TOOL_SPHERES = 32


def _box_spheres(h: np.ndarray, k: float, tol: float) -> np.ndarray:
    """Spheres (n,4) in the box frame covering a box with half extents h (3,)."""
    h_eff = max(float(h.min()), 0.01)
    n = np.maximum(1, np.ceil(h / (k * h_eff))).astype(int)
    c = h / n  # cell half sizes
    r = max(float(np.linalg.norm(c)) - tol, float(c.max()))
    axes = [np.linspace(-h[i] + c[i], h[i] - c[i], n[i]) for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return np.concatenate([centres, np.full((len(centres), 1), r)], axis=1)


def _cylinder_spheres(r: float, hh: float, k: float, tol: float) -> np.ndarray:
    """Spheres covering a z-axis cylinder of radius r and half height hh."""
    if hh >= r:
        n = max(1, math.ceil(hh / (k * r)))
        c = hh / n
        z = np.linspace(-hh + c, hh - c, n)
        rad = max(math.hypot(r, c) - tol, max(r, c))
        return np.stack([np.zeros(n), np.zeros(n), z, np.full(n, rad)], axis=1)
    # a disc: a grid of squares in xy over [-r, r]^2, kept where they meet the disc
    n = max(1, math.ceil(r / (k * max(hh, 0.005))))
    a = r / n
    g = np.linspace(-r + a, r - a, n)
    xy = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    nearest = np.clip(np.abs(xy) - a, 0, None)
    xy = xy[np.linalg.norm(nearest, axis=1) < r]
    rad = max(math.sqrt(2 * a * a + hh * hh) - tol, max(a, hh))
    return np.concatenate([xy, np.zeros((len(xy), 1)), np.full((len(xy), 1), rad)], axis=1)


def fit_primitive_spheres(prim: Primitive, k: float = 1.25, tol: float = SPHERE_TOLERANCE) -> np.ndarray:
    """Spheres (n,4) in the primitive's parent frame that cover the primitive's surface up to tol.

    Each sphere circumscribes one cell of a grid over the primitive (radius = cell half-diagonal
    − tol), so every surface point of the cell lies within ``tol`` of it; ``k`` sets how
    elongated a cell may be relative to the primitive's thinnest dimension.
    """
    if isinstance(prim, Sphere):
        local = np.array([[0.0, 0.0, 0.0, prim.radius]])
    elif isinstance(prim, Box):
        local = _box_spheres(np.asarray(prim.half_extents), k, tol)
    elif isinstance(prim, Cylinder):
        local = _cylinder_spheres(prim.radius, prim.height / 2, k, tol)
    else:  # pragma: no cover - the union is closed
        raise TypeError(type(prim))
    centres = transform_points_np(prim.T, local[:, :3])
    return np.concatenate([centres, local[:, 3:]], axis=1)


#: a held tool's primitives lie within this distance of the TCP (m), and there are at most so many
MAX_TOOL_REACH_M = 2.0
MAX_TOOL_PRIMITIVES = 64


@dataclass(frozen=True)
class Tool:
    """A tool: ``primitives`` in the TCP frame, plus where it came from (family, parameters)."""

    name: str
    primitives: tuple[Primitive, ...]
    family: str = ""
    params: dict = field(default_factory=dict, compare=False)
    extras: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if not self.primitives:
            raise InputError("a tool needs at least one primitive", "tool.primitives")

    def __hash__(self):
        return hash((self.name, self.primitives))

    @cached_property
    def spheres(self) -> np.ndarray:
        """(M,4) [x, y, z, r] in the TCP frame, M <= MAX_TOOL_SPHERES."""
        k = 1.25
        while True:
            s = np.concatenate([fit_primitive_spheres(p, k) for p in self.primitives])
            if len(s) <= MAX_TOOL_SPHERES:
                return s
            k *= 1.3

    def surface_points(self, n: int, seed: int = 0) -> np.ndarray:
        """n points (n,3) uniform by area on the tool's visible surface, TCP frame."""
        return sample_union_surface(self.primitives, n, np.random.default_rng(seed))

    def sdf(self, points_tcp) -> np.ndarray:
        from elmp.geometry.primitives import union_sdf

        return union_sdf(self.primitives, points_tcp)

    def mesh(self):
        """A trimesh of the tool in the TCP frame (a concatenation of its primitives' meshes)."""
        import trimesh

        return trimesh.util.concatenate([p.mesh() for p in self.primitives])

    @cached_property
    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre (3,), half extents (3,)) of the axis-aligned box around the tool, TCP frame
        (computed once per tool: every observation of a problem needs it), from the vertices of
        :meth:`mesh` (computed without trimesh: :func:`elmp.geometry.primitives.mesh_vertices`)."""
        from elmp.geometry.primitives import mesh_vertices

        v = np.concatenate([mesh_vertices(p) for p in self.primitives])
        lo, hi = v.min(axis=0), v.max(axis=0)
        c, h = (lo + hi) / 2, (hi - lo) / 2
        c.flags.writeable = h.flags.writeable = False
        return c, h

    def to_dict(self) -> dict:
        d = dict(self.extras)
        d.update(name=self.name, primitives=[p.to_dict() for p in self.primitives])
        if self.family:
            d["family"] = self.family
        if self.params:
            d["params"] = dict(self.params)
        return d

    @staticmethod
    def from_dict(d, where: str = "tool") -> Tool:
        d = require_mapping(d, where)
        name = require_key(d, "name", where)
        if not isinstance(name, str):
            raise InputError(f"expected a string, got {name!r}", f"{where}.name")
        prims = require_key(d, "primitives", where)
        if not isinstance(prims, list) or not prims:
            raise InputError("expected a non-empty list of primitives", f"{where}.primitives")
        if len(prims) > MAX_TOOL_PRIMITIVES:
            raise InputError(f"at most {MAX_TOOL_PRIMITIVES} primitives, got {len(prims)}", f"{where}.primitives")
        parsed = tuple(primitive_from_dict(p, f"{where}.primitives[{i}]") for i, p in enumerate(prims))
        for i, p in enumerate(parsed):
            reach = float(np.linalg.norm(p.center)) + p.bounding_radius
            if not reach <= MAX_TOOL_REACH_M:
                raise InputError(f"reaches {reach:.3g} m from the TCP; a held tool lies within {MAX_TOOL_REACH_M:g} m "
                                 "(primitives are in the TCP frame, metres)", f"{where}.primitives[{i}]")  # fmt: skip
        extras = {k: v for k, v in d.items() if k not in ("name", "primitives", "family", "params")}
        params = d.get("params") or {}
        require_mapping(params, f"{where}.params")
        family = d.get("family") or ""
        if not isinstance(family, str):
            raise InputError(f"expected a string, got {family!r}", f"{where}.family")
        return Tool(name, parsed, family, dict(params), extras)
