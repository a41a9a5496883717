"""Seeded procedural tools: families of plausible hand tools grasped by the Panda gripper.

Every tool is built in the TCP frame (origin between the fingertips, +z out of the gripper,
fingers closing along ±y, open to an 80 mm gap) so that it looks like a real grasp:

- its handle passes between the fingers and through the TCP (the origin lies inside the tool),
  with a cross-section of at most ``FINGER_GAP_HALF_Y`` in ±y where the fingers are;
- nothing enters the palm: in the palm's column (|x| < 0.035, |y| < 0.11) every point has
  z ≥ ``PALM_Z_MIN``;
- its extent (largest distance between two of its points) is at most ``MAX_TOOL_EXTENT``.

A tool is built in a *straight* frame (handle along +z), tilted by a random angle about y
(±``MAX_TILT_DEG``), checked against the grasp constraints (exactly: a small linear programme
per primitive) and, where the tilt lowered it into the palm, slid out along its handle axis.
A tool that still fails is re-drawn from the same generator, so a seed always gives one tool.

Names are ``"{family}-{seed}"``; ``make_tool(name)`` rebuilds the tool from its name and
``sample_tool(np.random.default_rng(s), family)`` gives the same tool as ``make_tool(f"{family}-{s}")``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder, Primitive, Sphere
from elmp.geometry.transforms import matrix_to_quat_np, quat_to_matrix_np
from elmp.tools.tool import Tool

TOOL_FAMILIES: tuple[str, ...] = (
    "wrench",
    "hammer",
    "screwdriver",
    "lbracket",
    "rod",
    "box",
    "spatula",
    "mallet",
)

#: largest distance between two points of a tool (m)
MAX_TOOL_EXTENT = 0.35
#: handles are tilted about the TCP's y axis by up to this angle
MAX_TILT_DEG = 15.0
#: keep-out of the palm (the generator keeps 2 mm more: ``PALM_Z_MIN + PALM_MARGIN``)
PALM_Z_MIN = -0.04
PALM_HALF_X = 0.035
PALM_HALF_Y = 0.11
PALM_MARGIN = 0.002
#: where the fingers are (slightly larger than the pads: |x| <= 0.01, z in [-0.045, 0.01])
FINGER_HALF_X = 0.012
FINGER_Z = (-0.045, 0.012)
#: the tool's half width in ±y between the fingers (inner faces at ±0.04)
FINGER_GAP_HALF_Y = 0.035

_MAX_TRIES = 64
_ROUND = 6  # decimals (µm) for centres and sizes: tidy files, exact JSON round trips

_I3 = np.eye(3)
_ALONG_X = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # R_y(+90°): local z -> x
_ALONG_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # R_x(-90°): local z -> y


# ----------------------------------------------------------------------------- primitives


def _stable_quat(R: np.ndarray) -> tuple[float, float, float, float]:
    """The wxyz quaternion of R, rounded and normalised until it is a fixed point of the parser's
    normalisation (so that ``Tool.from_dict(tool.to_dict()) == tool`` holds exactly)."""
    q = tuple(round(float(c), 9) + 0.0 for c in matrix_to_quat_np(R))
    for _ in range(8):
        n = math.sqrt(sum(c * c for c in q))
        q2 = tuple(c / n for c in q)
        if q2 == q:
            break
        q = q2
    return q  # type: ignore[return-value]


def _vec(v) -> tuple[float, float, float]:
    return tuple(round(float(c), _ROUND) + 0.0 for c in v)  # type: ignore[return-value]


class _Part:
    """A primitive under construction: kind, name, centre, rotation, sizes (straight frame)."""

    def __init__(self, kind: str, name: str, center, R=_I3, half=None, radius=0.0, height=0.0):
        self.kind, self.name = kind, name
        self.center = np.asarray(center, dtype=np.float64)
        self.R = np.asarray(R, dtype=np.float64)
        self.half = None if half is None else np.asarray(half, dtype=np.float64)
        self.radius, self.height = float(radius), float(height)

    def primitive(self, R_tilt: np.ndarray, offset: np.ndarray) -> Primitive:
        c = _vec(R_tilt @ self.center + offset)
        q = _stable_quat(R_tilt @ self.R)
        if self.kind == "box":
            return Box(c, q, _vec(self.half), self.name)
        return Cylinder(c, q, round(self.radius, _ROUND), round(self.height, _ROUND), self.name)


def _box(name, center, half, R=_I3) -> _Part:
    return _Part("box", name, center, R, half=half)


def _cyl(name, center, radius, height, R=_I3) -> _Part:
    return _Part("cylinder", name, center, R, radius=radius, height=height)


# ----------------------------------------------------------------------------- exact geometry


def primitive_aabb(prim: Primitive) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned bounds (lo (3,), hi (3,)) of a primitive in its parent frame."""
    c = np.asarray(prim.center, dtype=np.float64)
    if isinstance(prim, Sphere):
        e = np.full(3, prim.radius)
    else:
        R = quat_to_matrix_np(prim.quaternion)
        if isinstance(prim, Box):
            e = np.abs(R) @ np.asarray(prim.half_extents)
        else:
            a = R[:, 2]
            e = np.abs(a) * prim.height / 2 + prim.radius * np.sqrt(np.clip(1.0 - a * a, 0.0, None))
    return c - e, c + e


def extreme_in_region(prim: Primitive, direction, lo, hi) -> float | None:
    """min over p in (prim ∩ {lo <= p <= hi}) of direction·p, or None if they do not meet.

    Exact for boxes (a linear programme); cylinders are replaced by their circumscribed
    24-gon prism and spheres by their bounding cube, so the answer is never above the truth
    (by at most 0.9 % of a cylinder's radius).
    """
    d = np.asarray(direction, dtype=np.float64)
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    c = np.asarray(prim.center, dtype=np.float64)
    R = quat_to_matrix_np(prim.quaternion)
    A, b = [], []
    if isinstance(prim, Box):
        h = np.asarray(prim.half_extents)
        bounds = [(-h[i], h[i]) for i in range(3)]
    elif isinstance(prim, Cylinder):
        r, hh, n = prim.radius, prim.height / 2, 24
        rc = r / math.cos(math.pi / n)
        bounds = [(-rc, rc), (-rc, rc), (-hh, hh)]
        for k in range(n):
            phi = 2 * math.pi * k / n
            A.append([math.cos(phi), math.sin(phi), 0.0])
            b.append(r)
    else:
        bounds = [(-prim.radius, prim.radius)] * 3
    for j in range(3):
        if np.isfinite(hi[j]):
            A.append(R[j])
            b.append(hi[j] - c[j])
        if np.isfinite(lo[j]):
            A.append(-R[j])
            b.append(c[j] - lo[j])
    # the bounds as rows too: a bounded polytope {x : A x <= b} in 3-D
    for i, (lo_i, hi_i) in enumerate(bounds):
        e = np.zeros(3)
        e[i] = 1.0
        A += [e, -e]
        b += [hi_i, -lo_i]
    v = _polytope_min(d @ R, np.array(A, dtype=np.float64), np.array(b, dtype=np.float64))
    return None if v is None else float(d @ c + v)


@lru_cache(maxsize=64)
def _triples(n: int) -> np.ndarray:
    import itertools

    return np.array(list(itertools.combinations(range(n), 3)), dtype=np.intp).reshape(-1, 3)


def _polytope_min(obj: np.ndarray, A: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> float | None:
    """min obj·x over the bounded polytope {A x <= b} in R^3, or None if it is empty.

    Exact by vertex enumeration: the minimum of a linear function over a bounded polytope is
    attained at a vertex, and every vertex solves three of the constraints with equality. A
    few thousand 3×3 systems are solved at once by Cramer's rule, vectorised, where scipy's
    ``linprog`` pays its set-up on every call."""
    idx = _triples(len(A))
    n1, n2, n3 = A[idx[:, 0]], A[idx[:, 1]], A[idx[:, 2]]
    c23, c31, c12 = np.cross(n2, n3), np.cross(n3, n1), np.cross(n1, n2)
    det = np.einsum("ij,ij->i", n1, c23)
    ok = np.abs(det) > 1e-12
    if not ok.any():
        return None
    # Cramer's rule for the three planes n_i·x = b_i
    bb = b[idx[ok]]
    x = (bb[:, 0:1] * c23[ok] + bb[:, 1:2] * c31[ok] + bb[:, 2:3] * c12[ok]) / det[ok, None]
    feasible = (x @ A.T <= b + tol).all(axis=1)
    if not feasible.any():
        return None
    return float((x[feasible] @ obj).min())


_PALM_LO = np.array([-PALM_HALF_X, -PALM_HALF_Y, -np.inf])
_PALM_HI = np.array([PALM_HALF_X, PALM_HALF_Y, np.inf])
_FINGER_LO = np.array([-FINGER_HALF_X, -np.inf, FINGER_Z[0]])
_FINGER_HI = np.array([FINGER_HALF_X, np.inf, FINGER_Z[1]])


def palm_clearance_z(primitives) -> float:
    """Lowest z of the tool inside the palm's column (|x| < 0.035, |y| < 0.11); +inf if none."""
    low = np.inf
    for p in primitives:
        lo, hi = primitive_aabb(p)
        if lo[2] >= low or np.any(hi[:2] < _PALM_LO[:2]) or np.any(lo[:2] > _PALM_HI[:2]):
            continue
        if abs(lo[0]) <= PALM_HALF_X and abs(hi[0]) <= PALM_HALF_X and max(-lo[1], hi[1]) <= PALM_HALF_Y:
            low = min(low, float(lo[2]))  # wholly inside the column: its lowest point counts
            continue
        z = extreme_in_region(p, (0.0, 0.0, 1.0), _PALM_LO, _PALM_HI)
        if z is not None:
            low = min(low, z)
    return float(low)


def finger_half_width(primitives) -> float:
    """Largest |y| of the tool where the fingers are (|x| <= 0.012, z in [-0.045, 0.012]); 0 if none."""
    wide = 0.0
    for p in primitives:
        lo, hi = primitive_aabb(p)
        if max(-lo[1], hi[1]) <= wide or np.any(hi < _FINGER_LO) or np.any(lo > _FINGER_HI):
            continue
        for sign in (1.0, -1.0):
            v = extreme_in_region(p, (0.0, -sign, 0.0), _FINGER_LO, _FINGER_HI)
            if v is not None:
                wide = max(wide, -v)
    return float(wide)


def _hull_points(prim: Primitive) -> np.ndarray:
    """Points whose convex hull contains the primitive (corners; circumscribed cylinder rings)."""
    T = prim.T
    if isinstance(prim, Box):
        s = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        local = s * np.asarray(prim.half_extents)
    elif isinstance(prim, Cylinder):
        n = 48
        phi = 2 * np.pi * np.arange(n) / n
        rc = prim.radius / math.cos(math.pi / n)
        ring = np.stack([rc * np.cos(phi), rc * np.sin(phi)], axis=1)
        hh = prim.height / 2
        local = np.concatenate([np.c_[ring, np.full(n, hh)], np.c_[ring, np.full(n, -hh)]])
    else:
        s = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        local = s * prim.radius
    return local @ T[:3, :3].T + T[:3, 3]


def tool_extent(tool_or_primitives) -> float:
    """An upper bound (tight to 0.2 % of cylinder radii) on the largest distance between two
    points of the tool."""
    prims = tool_or_primitives.primitives if isinstance(tool_or_primitives, Tool) else tool_or_primitives
    pts = np.concatenate([_hull_points(p) for p in prims])
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
    return float(d.max())


def tool_reach(tool: Tool) -> float:
    """How far the tool extends beyond the TCP along +z (m, >= 0): its highest point.

    Computed exactly from the primitives (equal to the mesh vertices' max z for boxes, and
    at most 0.5 % of the radius above it for cylinders, whose meshes are inscribed polygons),
    so a TCP backed off by this clears the tool.
    """
    top = max(float(primitive_aabb(p)[1][2]) for p in tool.primitives if not p.is_padding)
    return max(top, 0.0)


# ----------------------------------------------------------------------------- families
# Each builder draws its parameters from rng and returns (parts, params) in the straight frame:
# the handle along +z from z_back (just in front of the palm) through the origin.


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return round(float(rng.uniform(lo, hi)), _ROUND)


def _choice(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def _z_back(rng) -> float:
    return _u(rng, -0.03, -0.012)


def _wrench(rng):
    zb = _z_back(rng)
    hy = _u(rng, 0.0025, 0.005)  # half thickness, pinched by the fingers
    hx = _u(rng, 0.007, 0.014)  # half width
    length = _u(rng, 0.10, 0.22)
    top = zb + length
    head = _choice(rng, ("box", "ring", "jaw"))
    p = dict(bar_half_width=hx, bar_half_thickness=hy, bar_length=length, head=head)
    parts = [_box("bar", (0, 0, zb + length / 2), (hx, hy, length / 2))]
    thick = round(hy + _u(rng, 0.001, 0.003), _ROUND)  # the head is thicker than the bar
    p["head_half_thickness"] = thick
    if head == "box":
        hw, hz = _u(rng, 1.4, 2.2) * hx, _u(rng, 0.01, 0.018)
        parts.append(_box("head", (0, 0, top), (hw, thick, hz)))
        p.update(head_half_width=hw, head_half_height=hz)
    elif head == "ring":
        r = _u(rng, max(1.3 * hx, 0.014), 0.028)
        parts.append(_cyl("head", (0, 0, top + 0.6 * r), r, 2 * thick, _ALONG_Y))
        p.update(head_radius=r)
    else:  # open jaw: a base and two prongs
        gap, pw = _u(rng, 0.005, 0.013), _u(rng, 0.004, 0.008)
        pl, bz = _u(rng, 0.008, 0.016), _u(rng, 0.005, 0.01)
        parts.append(_box("jaw_base", (0, 0, top), (gap + 2 * pw, thick, bz)))
        for side, name in ((1.0, "jaw_left"), (-1.0, "jaw_right")):
            # each prong runs through the base's full height: no faces hidden by less than 1 mm
            parts.append(_box(name, (side * (gap + pw), 0, top + pl), (pw, thick, bz + pl)))
        p.update(jaw_half_gap=gap, prong_half_width=pw, prong_half_length=pl, jaw_base_half_height=bz)
    return parts, p


def _handle(rng, zb, length, shapes=("cylinder", "box"), r=(0.011, 0.017)):
    """A handle from zb along +z: (part, params, its half sizes in x and y)."""
    shape = _choice(rng, shapes)
    if shape == "cylinder":
        radius = _u(rng, *r)
        return (
            _cyl("handle", (0, 0, zb + length / 2), radius, length),
            dict(handle="cylinder", handle_radius=radius, handle_length=length),
            (radius, radius),
        )
    hx, hy = _u(rng, 0.012, 0.02), _u(rng, 0.009, 0.015)
    return (
        _box("handle", (0, 0, zb + length / 2), (hx, hy, length / 2)),
        dict(handle="box", handle_half_width=hx, handle_half_thickness=hy, handle_length=length),
        (hx, hy),
    )


def _hammer(rng):
    zb = _z_back(rng)
    length = _u(rng, 0.18, 0.27)
    handle, p, (hx, hy) = _handle(rng, zb, length)
    top = zb + length
    axis = _choice(rng, ("x", "y"))
    cross = hy if axis == "x" else hx  # the handle's half size across the head
    shape = _choice(rng, ("box", "cylinder"))
    hl = _u(rng, 0.035, 0.065)  # half length of the head along its axis
    off = _u(rng, -0.3, 0.3) * hl  # the head sits off-centre on the handle
    p.update(head_axis=axis, head=shape, head_half_length=hl, head_offset=off)
    if shape == "box":
        hc, hz = max(_u(rng, 0.01, 0.018), cross + 0.002), _u(rng, 0.012, 0.02)
        half = (hl, hc, hz) if axis == "x" else (hc, hl, hz)
        centre = (off, 0, top - 0.5 * hz) if axis == "x" else (0, off, top - 0.5 * hz)
        head = _box("head", centre, half)
        p.update(head_half_width=hc, head_half_height=hz)
    else:
        r = max(_u(rng, 0.012, 0.02), cross + 0.003)
        centre = (off, 0, top - 0.5 * r) if axis == "x" else (0, off, top - 0.5 * r)
        head = _cyl("head", centre, r, 2 * hl, _ALONG_X if axis == "x" else _ALONG_Y)
        p.update(head_radius=r)
    return [handle, head], p


def _screwdriver(rng):
    zb = _z_back(rng)
    hl, hr = _u(rng, 0.075, 0.12), _u(rng, 0.011, 0.019)
    sl, sr = _u(rng, 0.05, 0.16), _u(rng, 0.002, 0.004)
    s0 = zb + hl - 0.005  # the shaft starts 5 mm inside the handle
    parts = [_cyl("handle", (0, 0, zb + hl / 2), hr, hl), _cyl("shaft", (0, 0, s0 + sl / 2), sr, sl)]
    return parts, dict(handle_length=hl, handle_radius=hr, shaft_length=sl, shaft_radius=sr)


def _lbracket(rng):
    zb = _z_back(rng)
    w, t = _u(rng, 0.01, 0.02), _u(rng, 0.0015, 0.004)  # half width, half thickness of the strip
    la, lb = _u(rng, 0.08, 0.2), _u(rng, 0.04, 0.14)
    bend = _choice(rng, ("x", "y"))
    side = _choice(rng, (1, -1))
    top = zb + la
    parts = [_box("leg_a", (0, 0, zb + la / 2), (w, t, la / 2))]
    if bend == "x":  # in the strip's plane
        parts.append(_box("leg_b", (side * (lb / 2 - w), 0, top - w), (lb / 2, t, w)))
    else:  # bent about the strip's width
        parts.append(_box("leg_b", (0, side * (lb / 2 - t), top - t), (w, lb / 2, t)))
    return parts, dict(half_width=w, half_thickness=t, leg_a_length=la, leg_b_length=lb, bend=bend, side=side)


def _rod(rng):
    orient = _choice(rng, ("axial", "cross"))
    shape = _choice(rng, ("cylinder", "box"))
    s = _u(rng, 0.005, 0.014)  # radius or half width in y
    sz = round(s * _u(rng, 1.0, 1.5), _ROUND)  # box: half size across the rod in the other direction
    p = dict(orientation=orient, shape=shape, section=s)
    if shape == "box":
        p["section_other"] = sz
    if orient == "axial":
        zb = _z_back(rng)
        length = _u(rng, 0.12, 0.30)
        centre, R = (0, 0, zb + length / 2), _I3
        half = (sz, s, length / 2)
    else:
        length = _u(rng, 0.10, 0.30)
        off = _u(rng, -1.0, 1.0) * (length / 2 - 0.03)
        zc = _u(rng, -0.5, 0.5) * s
        centre, R = (off, 0, zc), _ALONG_X
        half = (length / 2, s, sz)
        p.update(offset=off, height=zc)
    p["length"] = length
    if shape == "cylinder":
        return [_cyl("rod", centre, s, length, R)], p
    return [_box("rod", centre, half)], p


def _boxtool(rng):
    zb = _z_back(rng)
    hx, hy, hz = _u(rng, 0.02, 0.06), _u(rng, 0.02, 0.034), _u(rng, 0.02, 0.06)
    off = _u(rng, -0.01, 0.01)
    return [_box("box", (off, 0, zb + hz), (hx, hy, hz))], dict(half_x=hx, half_y=hy, half_z=hz, offset=off, bottom=zb)


def _spatula(rng):
    zb = _z_back(rng)
    hl, hr = _u(rng, 0.10, 0.18), _u(rng, 0.007, 0.013)
    bw, bt, bl = _u(rng, 0.025, 0.045), _u(rng, 0.001, 0.0025), _u(rng, 0.03, 0.06)
    plane = _choice(rng, ("xz", "yz"))
    top = zb + hl
    half = (bw, bt, bl) if plane == "xz" else (bt, bw, bl)
    parts = [_cyl("handle", (0, 0, zb + hl / 2), hr, hl), _box("blade", (0, 0, top + bl - 0.01), half)]
    return parts, dict(
        handle_length=hl,
        handle_radius=hr,
        blade_half_width=bw,
        blade_half_thickness=bt,
        blade_half_length=bl,
        blade_plane=plane,
    )


def _mallet(rng):
    zb = _z_back(rng)
    length = _u(rng, 0.15, 0.25)
    handle, p, _ = _handle(rng, zb, length, shapes=("cylinder",), r=(0.009, 0.015))
    r, hl = _u(rng, 0.022, 0.04), _u(rng, 0.035, 0.065)
    axis = _choice(rng, ("x", "y"))
    sink = _u(rng, 0.3, 0.6)  # how far the handle's end sits inside the head, in head radii
    top = zb + length
    head = _cyl("head", (0, 0, top - sink * r), r, 2 * hl, _ALONG_X if axis == "x" else _ALONG_Y)
    p.update(head_radius=r, head_half_length=hl, head_axis=axis, head_sink=sink)
    return [handle, head], p


_BUILDERS = {
    "wrench": _wrench,
    "hammer": _hammer,
    "screwdriver": _screwdriver,
    "lbracket": _lbracket,
    "rod": _rod,
    "box": _boxtool,
    "spatula": _spatula,
    "mallet": _mallet,
}
assert tuple(_BUILDERS) == TOOL_FAMILIES


# ----------------------------------------------------------------------------- sampling


def _build(family: str, seed: int, rng: np.random.Generator) -> Tool:
    name = f"{family}-{seed}"
    for _ in range(_MAX_TRIES):
        parts, params = _BUILDERS[family](rng)
        tilt = float(rng.uniform(-MAX_TILT_DEG, MAX_TILT_DEG))
        th = math.radians(tilt)
        c, s = math.cos(th), math.sin(th)
        R_tilt = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        offset = np.zeros(3)
        prims = tuple(part.primitive(R_tilt, offset) for part in parts)
        low = palm_clearance_z(prims)
        limit = PALM_Z_MIN + PALM_MARGIN
        if low < limit:  # slide the tool out of the palm along its (tilted) handle axis
            offset = R_tilt[:, 2] * ((limit - low) / math.cos(th) + 1e-4)
            prims = tuple(part.primitive(R_tilt, offset) for part in parts)
        tool = Tool(name, prims, family, {})
        if (
            float(tool.sdf(np.zeros((1, 3)))[0]) < -1e-3  # the handle goes through the TCP
            and palm_clearance_z(prims) >= limit - 1e-6
            and finger_half_width(prims) <= FINGER_GAP_HALF_Y
            and tool_extent(prims) <= MAX_TOOL_EXTENT
        ):
            params = {k: (round(v, _ROUND) if isinstance(v, float) else v) for k, v in params.items()}
            shift = round(float(np.linalg.norm(offset)), _ROUND)
            params.update(seed=seed, tilt_deg=round(tilt, _ROUND), shift=shift)
            return Tool(name, prims, family, params)
    raise RuntimeError(f"could not build a valid {family} tool from seed {seed}")  # pragma: no cover


def _fresh_seed(rng: np.random.Generator) -> int | None:
    """The integer s if rng is in the state of a fresh ``np.random.default_rng(s)``, else None."""
    bg = rng.bit_generator
    ss = getattr(bg, "seed_seq", None) or getattr(bg, "_seed_seq", None)
    entropy = getattr(ss, "entropy", None)
    if not isinstance(entropy, (int, np.integer)) or entropy < 0 or getattr(ss, "spawn_key", ()) != ():
        return None
    if type(bg) is not np.random.PCG64 or bg.state != np.random.default_rng(int(entropy)).bit_generator.state:
        return None
    return int(entropy)


def _check_family(family: str) -> str:
    if family not in TOOL_FAMILIES:
        known = ", ".join(TOOL_FAMILIES)
        raise InputError(f"unknown tool family {family!r} (known families: {known})", "tool")
    return family


def sample_tool(rng: np.random.Generator, family: str | None = None) -> Tool:
    """A random tool of ``family`` (None: a uniformly random family), named ``"{family}-{seed}"``.

    The name always rebuilds the tool through :func:`make_tool`: if rng is a fresh
    ``np.random.default_rng(s)`` (and a family is given) the tool is drawn from it directly and
    named after s, so ``sample_tool(np.random.default_rng(s), f) == make_tool(f"{f}-{s}")``;
    otherwise a seed is drawn from rng and the tool is built from that seed. Either way rng
    advances. The parameters drawn are in ``tool.params``.
    """
    if family is None:
        family = TOOL_FAMILIES[int(rng.integers(len(TOOL_FAMILIES)))]
    _check_family(family)
    seed = _fresh_seed(rng)
    if seed is None:
        seed = int(rng.integers(0, 2**31 - 1))
        rng = np.random.default_rng(seed)
    return _build(family, seed, rng)


def make_tool(name: str) -> Tool:
    """The tool named ``"{family}-{seed}"`` (e.g. ``"wrench-3"``), deterministic.

    Raises :class:`InputError` (field ``tool``) for a malformed name or an unknown family.
    """
    if not isinstance(name, str) or "-" not in name:
        known = ", ".join(TOOL_FAMILIES)
        raise InputError(f"bad tool name {name!r}: expected FAMILY-SEED, e.g. 'wrench-3' (families: {known})", "tool")
    family, _, seed_text = name.strip().rpartition("-")
    _check_family(family)
    if not (seed_text.isascii() and seed_text.isdigit()):
        raise InputError(f"bad tool name {name!r}: the seed after '-' must be a non-negative integer", "tool")
    seed = int(seed_text)
    return _build(family, seed, np.random.default_rng(seed))
