"""Posed geometric primitives (box, cylinder, sphere): the one shape vocabulary of elmp.

Scenes and tools are unions of these. Each primitive knows its pose, its exact surface area,
how to sample its surface uniformly by area, its exact signed distance (numpy, for sampling and
tests; the batched torch version lives in :mod:`elmp.geometry.sdf`), its mesh (trimesh) and its
dictionary form of ``docs/formats.md`` (``center``, ``quaternion`` wxyz, ``half_extents`` /
``radius`` / ``height`` = full height).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from elmp.errors import InputError, as_positive, as_unit_quaternion, as_vector, require_key, require_mapping
from elmp.geometry.transforms import invert_transform_np, pose_to_matrix_np, transform_points_np

#: distance reported where a scene has no obstacle at all (fits float16 too); the radius of padding
#: spheres is ``-FAR``
FAR = 1.0e4

IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)


def _box_sdf_local(p: np.ndarray, h: np.ndarray) -> np.ndarray:
    q = np.abs(p) - h
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def _cylinder_sdf_local(p: np.ndarray, r: float, hh: float) -> np.ndarray:
    q = np.stack([np.linalg.norm(p[..., :2], axis=-1) - r, np.abs(p[..., 2]) - hh], axis=-1)
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


@dataclass(frozen=True)
class _Posed:
    center: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]

    @cached_property
    def T(self) -> np.ndarray:
        """T_frame_primitive (4,4): the primitive's pose in its parent frame (world or TCP). Read-only."""
        T = pose_to_matrix_np(self.center, self.quaternion)
        T.setflags(write=False)
        return T

    def sdf(self, points) -> np.ndarray:
        """Exact signed distance (m) of points (N,3) in the parent frame; negative inside."""
        local = transform_points_np(invert_transform_np(self.T), np.atleast_2d(points))
        return self._sdf_local(local)

    def sample_surface(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n points (n,3), uniform by area on the surface, in the parent frame."""
        return transform_points_np(self.T, self._sample_local(n, rng))

    def transformed(self, T_new_parent: np.ndarray):
        """The same primitive expressed in another frame: T_new_parent @ T_parent_prim."""
        from elmp.geometry.transforms import matrix_to_pose_np

        c, q = matrix_to_pose_np(np.asarray(T_new_parent) @ self.T)
        return self._replace_pose(tuple(c.tolist()), tuple(q.tolist()))


@dataclass(frozen=True)
class Box(_Posed):
    half_extents: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""
    type: str = field(default="box", init=False)
    extras: dict = field(default_factory=dict, compare=False, hash=False, repr=False)

    @property
    def is_padding(self) -> bool:
        return min(self.half_extents) <= 0.0

    @property
    def area(self) -> float:
        a, b, c = self.half_extents
        return 8.0 * (a * b + b * c + a * c)

    @property
    def bounding_radius(self) -> float:
        return float(np.linalg.norm(self.half_extents))

    def _sdf_local(self, p):
        return _box_sdf_local(p, np.asarray(self.half_extents))

    def sample_surface(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n points (n,3), uniform by area on the surface, in the parent frame (the compiled
        sampler that also serves unions of boxes, :func:`elmp.geometry.compiled.box_surface_points`)."""
        from elmp.geometry.compiled import box_surface_points

        return box_surface_points([self], [int(n)], rng)

    def mesh(self):
        import trimesh

        return trimesh.creation.box(extents=2 * np.asarray(self.half_extents), transform=self.T)

    def _replace_pose(self, c, q):
        return Box(c, q, self.half_extents, self.name, self.extras)

    def to_dict(self) -> dict:
        return {
            **self.extras,
            "type": "box",
            "name": self.name,
            "center": list(self.center),
            "quaternion": list(self.quaternion),
            "half_extents": list(self.half_extents),
        }


@dataclass(frozen=True)
class Cylinder(_Posed):
    """Axis along the local z; ``height`` is the full height."""

    radius: float = 0.0
    height: float = 0.0
    name: str = ""
    type: str = field(default="cylinder", init=False)
    extras: dict = field(default_factory=dict, compare=False, hash=False, repr=False)

    @property
    def is_padding(self) -> bool:
        return self.radius <= 0.0 or self.height <= 0.0

    @property
    def area(self) -> float:
        return 2 * np.pi * self.radius * self.height + 2 * np.pi * self.radius**2

    @property
    def bounding_radius(self) -> float:
        return float(np.hypot(self.radius, self.height / 2))

    def _sdf_local(self, p):
        return _cylinder_sdf_local(p, self.radius, self.height / 2)

    def _sample_local(self, n, rng):
        r, hh = self.radius, self.height / 2
        side = 2 * np.pi * r * self.height
        cap = np.pi * r * r
        part = rng.choice(3, size=n, p=np.array([side, cap, cap]) / (side + 2 * cap))
        theta = rng.uniform(0, 2 * np.pi, size=n)
        rho = np.where(part == 0, r, r * np.sqrt(rng.uniform(0, 1, size=n)))
        z = np.where(part == 0, rng.uniform(-hh, hh, size=n), np.where(part == 1, hh, -hh))
        return np.stack([rho * np.cos(theta), rho * np.sin(theta), z], axis=-1)

    def mesh(self):
        import trimesh

        return trimesh.creation.cylinder(radius=self.radius, height=self.height, sections=CYLINDER_SECTIONS,
                                         transform=self.T)  # fmt: skip

    def _replace_pose(self, c, q):
        return Cylinder(c, q, self.radius, self.height, self.name, self.extras)

    def to_dict(self) -> dict:
        return {
            **self.extras,
            "type": "cylinder",
            "name": self.name,
            "center": list(self.center),
            "quaternion": list(self.quaternion),
            "radius": self.radius,
            "height": self.height,
        }


@dataclass(frozen=True)
class Sphere(_Posed):
    radius: float = 0.0
    name: str = ""
    type: str = field(default="sphere", init=False)
    extras: dict = field(default_factory=dict, compare=False, hash=False, repr=False)

    @property
    def is_padding(self) -> bool:
        return self.radius <= 0.0

    @property
    def area(self) -> float:
        return 4 * np.pi * self.radius**2

    @property
    def bounding_radius(self) -> float:
        return self.radius

    def _sdf_local(self, p):
        return np.linalg.norm(p, axis=-1) - self.radius

    def _sample_local(self, n, rng):
        v = rng.normal(size=(n, 3))
        return self.radius * v / np.linalg.norm(v, axis=-1, keepdims=True)

    def mesh(self):
        import trimesh

        m = trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=self.radius)
        m.apply_transform(self.T)
        return m

    def _replace_pose(self, c, q):
        return Sphere(c, q, self.radius, self.name, self.extras)

    def to_dict(self) -> dict:
        return {**self.extras, "type": "sphere", "name": self.name, "center": list(self.center), "radius": self.radius}


Primitive = Box | Cylinder | Sphere
PRIMITIVE_TYPES = ("box", "cylinder", "sphere")


def primitive_from_dict(d, where: str = "") -> Primitive:
    """Parse one primitive (docs/formats.md); raises :class:`InputError` naming the bad field."""
    d = require_mapping(d, where)
    kind = require_key(d, "type", where)
    if kind not in PRIMITIVE_TYPES:
        raise InputError(f"unknown primitive type {kind!r} (expected one of {PRIMITIVE_TYPES})", f"{where}.type")
    center = as_vector(require_key(d, "center", where), 3, f"{where}.center")
    name = d.get("name") or ""
    if not isinstance(name, str):
        raise InputError(f"expected a string, got {name!r}", f"{where}.name")
    known = {"type", "name", "center", "quaternion", "half_extents", "radius", "height"}
    extras = {k: v for k, v in d.items() if k not in known}
    if kind == "sphere":
        quat = as_unit_quaternion(d["quaternion"], f"{where}.quaternion") if "quaternion" in d else IDENTITY_QUAT
        return Sphere(center, quat, as_positive(require_key(d, "radius", where), f"{where}.radius"), name, extras)
    quat = as_unit_quaternion(require_key(d, "quaternion", where), f"{where}.quaternion")
    if kind == "box":
        he = as_vector(require_key(d, "half_extents", where), 3, f"{where}.half_extents")
        for i, v in enumerate(he):
            as_positive(v, f"{where}.half_extents[{i}]")
        return Box(center, quat, he, name, extras)
    radius = as_positive(require_key(d, "radius", where), f"{where}.radius")
    height = as_positive(require_key(d, "height", where), f"{where}.height")
    return Cylinder(center, quat, radius, height, name, extras)


def union_sdf(primitives, points) -> np.ndarray:
    """min over primitives of their exact SDF; +inf for an empty list. points (N,3) -> (N,)."""
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    out = np.full(len(points), np.inf)
    for p in primitives:
        if not p.is_padding:
            out = np.minimum(out, p.sdf(points))
    return out


def _sample_primitives(prims, counts, rng: np.random.Generator) -> np.ndarray:
    """``counts[i]`` points uniform by area on each of ``prims`` (parent frame), concatenated:
    every box in one compiled pass (:func:`elmp.geometry.compiled.box_surface_points`), the other
    kinds one primitive at a time. The order is boxes first (callers permute)."""
    from elmp.geometry.compiled import box_surface_points

    counts = np.asarray(counts, dtype=np.int64)
    is_box = np.array([isinstance(p, Box) for p in prims]) & (counts > 0)
    parts = []
    if is_box.any():
        parts.append(box_surface_points([p for p, b in zip(prims, is_box) if b], counts[is_box], rng))
    parts += [p.sample_surface(int(k), rng) for p, k, b in zip(prims, counts, is_box) if k > 0 and not b]
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def sample_union_surface(primitives, n: int, rng: np.random.Generator, exclude_inside: bool = True) -> np.ndarray:
    """n points (n,3) uniform by area on the *outer* surface of a union of primitives.

    Points of one primitive's surface that lie inside another primitive (hidden faces) are
    rejected when ``exclude_inside`` and re-drawn, so the cloud shows what a camera could see.
    """
    prims = [p for p in primitives if not p.is_padding]
    if not prims:
        raise InputError("cannot sample points on an empty set of primitives", "obstacles")
    areas = np.array([p.area for p in prims])
    out: list[np.ndarray] = []
    have = 0
    arrays = None
    for _ in range(20):
        m = max(int(1.3 * (n - have)) + 8, 16)
        counts = rng.multinomial(m, areas / areas.sum())
        pts = _sample_primitives(prims, counts, rng)
        if exclude_inside and len(prims) > 1:
            # inside another primitive by more than 1 mm -> hidden (compiled: one pass, early exit)
            from elmp.geometry.compiled import hidden_free, scene_arrays

            if arrays is None:
                arrays = scene_arrays(prims)
            pts = pts[hidden_free(pts, arrays)]
        out.append(pts)
        have += len(pts)
        if have >= n:
            break
    pts = np.concatenate(out)
    if len(pts) < n:  # fully hidden union (degenerate); fall back to plain sampling
        pts = np.concatenate([pts, prims[0].sample_surface(n - len(pts), rng)])
    return pts[rng.permutation(len(pts))[:n]]


#: trimesh's icosahedron (``trimesh/resources/creation.json``): :func:`mesh_vertices` builds the
#: vertices of trimesh's icosphere from it, number for number
_ICO_VERTICES = np.array([
    [-0.5257311121191336, 0.85065080835204, 0.0], [0.5257311121191336, 0.85065080835204, 0.0],
    [-0.5257311121191336, -0.85065080835204, 0.0], [0.5257311121191336, -0.85065080835204, 0.0],
    [0.0, -0.5257311121191336, 0.85065080835204], [0.0, 0.5257311121191336, 0.85065080835204],
    [0.0, -0.5257311121191336, -0.85065080835204], [0.0, 0.5257311121191336, -0.85065080835204],
    [0.85065080835204, 0.0, -0.5257311121191336], [0.85065080835204, 0.0, 0.5257311121191336],
    [-0.85065080835204, 0.0, -0.5257311121191336], [-0.85065080835204, 0.0, 0.5257311121191336],
])  # fmt: skip
_ICO_FACES = np.array([
    [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
    [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
    [8, 6, 7], [9, 8, 1],
])  # fmt: skip
#: sections of a cylinder's mesh, subdivisions of a sphere's (the meshes the checkers and the
#: observation's tool box use)
CYLINDER_SECTIONS = 32
SPHERE_SUBDIVISIONS = 2


def _transformed(points: np.ndarray, T: np.ndarray, skip_ptp: bool) -> np.ndarray:
    """``points`` moved by ``T`` with trimesh's arithmetic (``transform_points``; ``skip_ptp``:
    ``Trimesh.apply_transform``'s own identity test first), so the results are trimesh's bits."""
    T = np.asarray(T, dtype=np.float64)
    if skip_ptp and float(np.ptp(T - np.eye(4))) < 1e-8:
        return points
    if np.abs(T - np.eye(4)).max() < 1e-8:
        return points.copy()
    return np.dot(T, np.column_stack((points, np.ones(len(points)))).T).T[:, :3]


def _icosphere_vertices(radius: float, subdivisions: int) -> np.ndarray:
    """The vertices of ``trimesh.creation.icosphere(subdivisions, radius)`` (as a set: the order
    may differ), without trimesh."""
    v, f = _ICO_VERTICES.copy(), _ICO_FACES
    for _ in range(subdivisions):
        edges = np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        m = inverse.reshape(-1, 3) + len(v)  # the midpoints of (a, b), (b, c), (c, a)
        f = np.column_stack([f[:, 0], m[:, 0], m[:, 2], m[:, 0], f[:, 1], m[:, 1], m[:, 2], m[:, 1], f[:, 2],
                             m[:, 0], m[:, 1], m[:, 2]]).reshape(-1, 3)  # fmt: skip
        v = np.vstack((v, v[unique].mean(axis=1)))
        scalar = np.sqrt(np.dot(v**2, [1, 1, 1]))
        v += v / scalar.reshape((-1, 1)) * (float(radius) - scalar).reshape((-1, 1))
    return v


def mesh_vertices(p) -> np.ndarray:
    """(V, 3) the vertices of primitive ``p``'s mesh (:meth:`Box.mesh`, ...) computed as trimesh
    computes them, bit for bit, without importing trimesh (a second of start-up): the tool's
    bounding box of every observation is their extent."""
    if isinstance(p, Box):
        v = np.array([[i, j, k] for i in (0.0, 1.0) for j in (0.0, 1.0) for k in (0.0, 1.0)]) - 0.5
        v *= np.asarray(2 * np.asarray(p.half_extents), dtype=np.float64)
        return _transformed(v, p.T, skip_ptp=True)
    if isinstance(p, Cylinder):
        half = abs(float(p.height)) / 2.0
        profile = np.array([[0, -half], [p.radius, -half], [p.radius, half], [0, half]], dtype=np.float64)
        theta = np.linspace(0, np.pi * 2.0, CYLINDER_SECTIONS + 1)
        ring = np.column_stack((np.cos(theta), np.sin(theta)))
        per = len(profile)
        xy = np.tile(ring, (1, per)).reshape((-1, 2)) * np.tile(profile[:, 0], len(ring)).reshape((-1, 1))
        v = np.column_stack((xy, np.tile(profile[:, 1], len(ring))))[:-per]
        return _transformed(v, p.T, skip_ptp=False)
    if isinstance(p, Sphere):
        return _transformed(_icosphere_vertices(p.radius, SPHERE_SUBDIVISIONS), p.T, skip_ptp=True)
    raise TypeError(f"no mesh for {type(p).__name__}")
