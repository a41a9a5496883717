"""What every procedural scene family shares: the sample type, primitive builders, regions and
the candidate-pose samplers.

A family module exposes ``sample(rng) -> EnvironmentSample`` and ``build(seed) -> EnvironmentSample``.
``sample`` draws one integer seed from ``rng`` and calls ``build``; the seed is recorded in
``scene.extras["seed"]``, so any scene can be rebuilt from its file. Everything random is drawn
from that seed only.

Frames and conventions (all families):
- metres, radians, quaternions (w, x, y, z); obstacle poses in the robot base frame (robot at
  the origin, z up, facing +x);
- every obstacle is a box, a vertical cylinder or a sphere whose rotation is a pure yaw, so the
  builders here take a yaw angle instead of a quaternion;
- no obstacle enters the robot-base keep-out box ``|x| < 0.22, |y| < 0.22, z < 0.5``
  (:func:`intersects_keepout`), which every family enforces when it places furniture;
- candidate TCP poses ``(n,4,4)`` are for the bare gripper: the TCP z axis is the approach
  direction (hand → fingertips), the TCP y axis is the finger-opening direction (the hand is
  ~0.2 m wide along it) and the TCP x axis is the hand's thin (~0.06 m) direction.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from elmp.geometry.primitives import Box, Cylinder, Primitive, Sphere
from elmp.types import Scene

# ----------------------------------------------------------------------------- constants

#: The robot-base keep-out box: no obstacle may intersect ``|x|,|y| < KEEPOUT_HALF_XY, z < KEEPOUT_TOP``.
KEEPOUT_HALF_XY = 0.22
KEEPOUT_TOP = 0.5
#: Extra gap kept between furniture and the keep-out box when placing it.
KEEPOUT_MARGIN = 0.01

#: Bare Panda hand, in the TCP frame (used to keep candidate poses clear of walls).
HAND_HALF_WIDTH = 0.10  # along TCP y
HAND_HALF_THICKNESS = 0.03  # along TCP x
HAND_LENGTH = 0.1034  # from the TCP back to the hand base, along -z
FINGER_LENGTH = 0.045  # the hand body starts this far behind the TCP
FINGER_HALF_WIDTH = 0.055  # fully open fingers, along TCP y
FINGER_HALF_THICKNESS = 0.012  # along TCP x
WRIST_RADIUS = 0.065  # flange / link7 radius behind the hand

#: Candidate TCP positions are kept at least this far (m) from every obstacle.
TCP_MARGIN = 0.011


# ----------------------------------------------------------------------------- the sample


@dataclass
class EnvironmentSample:
    """One scene of a family plus the samplers of candidate TCP poses that belong with it.

    ``sample_targets(rng, n)`` -> ``(n,4,4)`` candidate goal poses ``T_world_tcp``;
    ``sample_starts(rng, n)`` -> ``(n,4,4)`` candidate start TCP poses, or ``None`` when the start
    is the neutral configuration plus noise. Candidates are for the bare gripper; callers shift
    them by the tool length and reject the infeasible ones (no IK, collision).
    """

    env: str
    scene: Scene
    sample_targets: Callable[[np.random.Generator, int], np.ndarray]
    sample_starts: Callable[[np.random.Generator, int], np.ndarray] | None


def draw_seed(rng: np.random.Generator) -> int:
    """One scene seed from the caller's generator (the only randomness a family consumes)."""
    return int(rng.integers(0, 2**63 - 1))


def make_scene(env: str, seed: int, variant: str, obstacles: Sequence[Primitive], **extras) -> Scene:
    """A :class:`Scene` with ``extras = {"env", "seed", "variant", **extras}`` (JSON-ready)."""
    return Scene(tuple(obstacles), {"env": env, "seed": int(seed), "variant": variant, **extras})


def uniform_around(rng: np.random.Generator, center: float, radius: float) -> float:
    """``U(center ± radius)``."""
    return float(rng.uniform(center - radius, center + radius))


# ----------------------------------------------------------------------------- primitives


def _floats(v) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


def yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation by ``yaw`` about +z, with w >= 0."""
    yaw = math.remainder(float(yaw), 2 * math.pi)
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def box(center, half_extents, yaw: float = 0.0, name: str = "") -> Box:
    return Box(_floats(center), yaw_quat(yaw), _floats(half_extents), name)


def cylinder(center, radius: float, height: float, yaw: float = 0.0, name: str = "") -> Cylinder:
    """A vertical cylinder; ``height`` is the full height."""
    return Cylinder(_floats(center), yaw_quat(yaw), float(radius), float(height), name)


def sphere(center, radius: float, name: str = "") -> Sphere:
    return Sphere(_floats(center), (1.0, 0.0, 0.0, 0.0), float(radius), name)


@dataclass(frozen=True)
class YawFrame:
    """A frame at ``origin`` rotated by ``yaw`` about z: ``world = origin + Rz(yaw) @ local``."""

    origin: tuple[float, float, float]
    yaw: float

    @cached_property
    def R(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def point(self, local) -> np.ndarray:
        """local (...,3) -> world (...,3)."""
        return np.asarray(local, dtype=np.float64) @ self.R.T + np.asarray(self.origin)

    def vector(self, local) -> np.ndarray:
        return np.asarray(local, dtype=np.float64) @ self.R.T

    def to_local(self, world) -> np.ndarray:
        return (np.asarray(world, dtype=np.float64) - np.asarray(self.origin)) @ self.R

    def box(self, center, half_extents, yaw: float = 0.0, name: str = "") -> Box:
        """A box given in this frame, returned in the world frame."""
        return box(self.point(center), half_extents, self.yaw + yaw, name)

    def cylinder(self, center, radius, height, name: str = "") -> Cylinder:
        return cylinder(self.point(center), radius, height, self.yaw, name)

    def sphere(self, center, radius, name: str = "") -> Sphere:
        return sphere(self.point(center), radius, name)

    def region(self, lo, hi, name: str = "") -> Region:
        """The axis-aligned (in this frame) box [lo, hi] as a world :class:`Region`."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        return Region(_floats(self.point((lo + hi) / 2)), float(self.yaw), _floats((hi - lo) / 2), name)


def box_from_bounds(frame: YawFrame, lo, hi, name: str = "") -> Box:
    """The box spanning [lo, hi] (3-vectors, in ``frame``), in the world frame."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return frame.box((lo + hi) / 2, (hi - lo) / 2, 0.0, name)


# ----------------------------------------------------------------------------- regions


@dataclass(frozen=True)
class Region:
    """An oriented box (centre, yaw about z, half extents) where candidate TCP positions lie."""

    center: tuple[float, float, float]
    yaw: float
    half_extents: tuple[float, float, float]
    name: str = ""

    @property
    def frame(self) -> YawFrame:
        return YawFrame(self.center, self.yaw)

    def to_local(self, points) -> np.ndarray:
        return self.frame.to_local(points)

    def contains(self, points, margin: float = 0.0) -> np.ndarray:
        """(N,3) world points -> (N,) bool: inside the box shrunk by ``margin``."""
        local = np.atleast_2d(self.to_local(points))
        return np.all(np.abs(local) <= np.asarray(self.half_extents) - margin + 1e-9, axis=-1)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "center": list(self.center),
            "yaw": self.yaw,
            "half_extents": list(self.half_extents),
        }

    @staticmethod
    def from_dict(d) -> Region:
        return Region(_floats(d["center"]), float(d["yaw"]), _floats(d["half_extents"]), str(d.get("name", "")))


# ----------------------------------------------------------------------------- keep-out


def _primitive_obb(p: Primitive) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre (3,), rotation (3,3), half extents (3,)) of a box enclosing the primitive."""
    R = p.T[:3, :3]
    if isinstance(p, Box):
        h = np.asarray(p.half_extents)
    elif isinstance(p, Cylinder):
        h = np.array([p.radius, p.radius, p.height / 2])
    else:
        h = np.full(3, p.radius)
    return np.asarray(p.center, dtype=np.float64), R, h


_EYE = np.eye(3)


def obb_intersects_aabb(c, R, h, lo, hi) -> bool:
    """Separating-axis test of an oriented box (centre c, rotation R, half extents h) against
    the axis-aligned box [lo, hi]. True when they overlap (touching counts as overlap)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    ca, ha = (lo + hi) / 2, (hi - lo) / 2
    d = np.asarray(c, dtype=np.float64) - ca
    R = np.asarray(R, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    cross = np.cross(_EYE[:, None, :], R.T[None, :, :]).reshape(9, 3)  # e_i × R[:, j]
    norm = np.linalg.norm(cross, axis=1)
    axes = np.concatenate([_EYE, R.T, cross[norm > 1e-9] / norm[norm > 1e-9, None]])
    ra = np.abs(axes) @ ha
    rb = np.abs(axes @ R) @ h
    return bool(np.all(np.abs(axes @ d) <= ra + rb))


def intersects_keepout(p: Primitive, margin: float = 0.0) -> bool:
    """Whether primitive ``p`` may enter the robot-base keep-out box grown by ``margin``.

    Spheres are tested exactly, boxes exactly (separating axes), cylinders through their
    enclosing box (conservative: may report an overlap that is not there)."""
    m = KEEPOUT_HALF_XY + margin
    lo = np.array([-m, -m, -1e3])
    hi = np.array([m, m, KEEPOUT_TOP + margin])
    c = np.asarray(p.center, dtype=np.float64)
    gap = float(np.linalg.norm(c - np.clip(c, lo, hi)))
    if isinstance(p, Sphere) or gap > p.bounding_radius:
        return gap <= p.bounding_radius
    c, R, h = _primitive_obb(p)
    return obb_intersects_aabb(c, R, h, lo, hi)


@dataclass(frozen=True)
class Part:
    """A primitive given in a furniture frame, before the furniture is placed.

    ``kind`` is ``"box"`` (``size`` = half extents), ``"cylinder"`` (``size`` = (radius, full
    height), vertical) or ``"sphere"`` (``size`` = (radius,)); ``yaw`` is relative to the frame."""

    kind: str
    center: tuple[float, float, float]
    size: tuple[float, ...]
    yaw: float = 0.0
    name: str = ""

    @staticmethod
    def from_bounds(lo, hi, name: str = "") -> Part:
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        return Part("box", _floats((lo + hi) / 2), _floats((hi - lo) / 2), 0.0, name)

    @property
    def half_extents(self) -> np.ndarray:
        """Half extents of the enclosing box in the part's own frame."""
        if self.kind == "box":
            return np.asarray(self.size, dtype=np.float64)
        if self.kind == "cylinder":
            return np.array([self.size[0], self.size[0], self.size[1] / 2])
        return np.full(3, self.size[0])

    def to_world(self, F: YawFrame) -> Primitive:
        if self.kind == "box":
            return F.box(self.center, self.size, self.yaw, self.name)
        if self.kind == "cylinder":
            return cylinder(F.point(self.center), self.size[0], self.size[1], F.yaw + self.yaw, self.name)
        return F.sphere(self.center, self.size[0], self.name)


class _PartArrays:
    """The parts of one piece of furniture as arrays, for fast repeated keep-out tests."""

    def __init__(self, parts: Sequence[Part]):
        self.centers = np.array([p.center for p in parts], dtype=np.float64).reshape(-1, 3)
        self.yaw = np.array([p.yaw for p in parts], dtype=np.float64)
        self.half = np.array([p.half_extents for p in parts], dtype=np.float64).reshape(-1, 3)
        self.round = np.array([p.kind != "box" for p in parts], dtype=bool)  # cylinder / sphere
        self.sphere = np.array([p.kind == "sphere" for p in parts], dtype=bool)

    def clear(self, F: YawFrame, margin: float) -> bool:
        if len(self.centers) == 0:
            return True
        m, top = KEEPOUT_HALF_XY + margin, KEEPOUT_TOP + margin
        c = F.point(self.centers)
        hx, hy, hz = self.half.T
        # boxes (yaw-only): 2-D separating axes on x, y and the box's own axes, plus the z range
        phi = F.yaw + self.yaw
        co, si = np.abs(np.cos(phi)), np.abs(np.sin(phi))
        u = np.cos(phi) * c[:, 0] + np.sin(phi) * c[:, 1]
        v = -np.sin(phi) * c[:, 0] + np.cos(phi) * c[:, 1]
        box_hit = (
            (np.abs(c[:, 0]) <= m + hx * co + hy * si)
            & (np.abs(c[:, 1]) <= m + hx * si + hy * co)
            & (np.abs(u) <= hx + m * (co + si))
            & (np.abs(v) <= hy + m * (co + si))
            & (c[:, 2] - hz <= top)
        )
        # vertical cylinders exactly (circle vs square, z range); spheres exactly
        q = np.clip(c, [-m, -m, -np.inf], [m, m, top])
        d_xy = np.hypot(c[:, 0] - q[:, 0], c[:, 1] - q[:, 1])
        round_hit = np.where(self.sphere, np.linalg.norm(c - q, axis=1) <= hx, (d_xy <= hx) & (c[:, 2] - hz <= top))
        return not bool(np.any(np.where(self.round, round_hit, box_hit)))


def place_parts(
    parts: Sequence[Part], frame: Callable[[float], YawFrame], step: float = 0.02, max_steps: int = 200
) -> tuple[list[Primitive], YawFrame]:
    """Place furniture made of ``parts`` with ``frame(shift)`` for shift = 0, step, 2·step, …
    (the caller's frame moves away from the robot as the shift grows) until it is clear of the
    keep-out box. Returns the world primitives and the frame used."""
    arrays = _PartArrays(parts)
    for i in range(max_steps):
        F = frame(i * step)
        if arrays.clear(F, KEEPOUT_MARGIN):
            return [p.to_world(F) for p in parts], F
    raise RuntimeError("could not place the furniture clear of the robot base")  # pragma: no cover


def radial_direction(xy) -> np.ndarray:
    """Unit vector from the robot base towards ``xy`` (+x when ``xy`` is at the base)."""
    v = np.asarray(xy, dtype=np.float64)[:2]
    n = np.linalg.norm(v)
    return np.array([1.0, 0.0]) if n < 1e-6 else v / n


# ----------------------------------------------------------------------------- fast SDF


class SceneSDF:
    """Signed distance of a list of primitives with the inverse poses computed once."""

    def __init__(self, prims: Sequence[Primitive]):
        self._prims = [p for p in prims if not p.is_padding]
        self._items = None  # built on first use: scene generation does not pay for it

    def _build(self):
        self._items = []
        for p in self._prims:
            T = p.T
            Rt = T[:3, :3].T
            self._items.append((p, Rt, -Rt @ T[:3, 3]))

    def __call__(self, points) -> np.ndarray:
        if self._items is None:
            self._build()
        points = np.atleast_2d(np.asarray(points, dtype=np.float64))
        out = np.full(len(points), np.inf)
        for p, Rt, t in self._items:
            out = np.minimum(out, p._sdf_local(points @ Rt.T + t))
        return out


# ----------------------------------------------------------------------------- rotations


def frames_from_zx(z: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Rotations (n,3,3) with columns (x, y = z × x, z); ``x`` is orthogonalised against ``z``."""
    z = np.asarray(z, dtype=np.float64)
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.asarray(x, dtype=np.float64)
    x = x - np.sum(x * z, axis=-1, keepdims=True) * z
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def rpy_matrices(roll, pitch, yaw) -> np.ndarray:
    """Batched URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll), (n,) each -> (n,3,3)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.stack(
        [
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * sp * cr + sy * sr,
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * sp * cr - cy * sr,
            -sp,
            cp * sr,
            cp * cr,
        ],
        axis=-1,
    )
    return R.reshape(np.shape(roll) + (3, 3))


def rotz(yaw) -> np.ndarray:
    """(n,) -> (n,3,3) rotations about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(np.shape(yaw) + (3, 3))


def poses(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(n,3,3), (n,3) -> (n,4,4)."""
    n = len(p)
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T


# ----------------------------------------------------------------------------- candidate samplers


def filtered(
    draw: Callable[[np.random.Generator, int], np.ndarray],
    prims: Sequence[Primitive],
    margin: float = TCP_MARGIN,
    max_rounds: int = 30,
):
    """Wrap a raw pose sampler so that every returned TCP position is > ``margin`` from all
    obstacles (draws again as needed). Returns ``sample(rng, n) -> (n,4,4)``."""
    sdf = SceneSDF(prims)

    def sample(rng: np.random.Generator, n: int) -> np.ndarray:
        n = int(n)
        if n <= 0:
            return np.zeros((0, 4, 4))
        got, have = [], 0
        for _ in range(max_rounds):
            T = draw(rng, max(2 * (n - have), 8))
            T = T[sdf(T[:, :3, 3]) > margin]
            got.append(T)
            have += len(T)
            if have >= n:
                break
        out = np.concatenate(got)
        if len(out) == 0:  # pragma: no cover - the families' regions always leave free space
            raise RuntimeError("no collision-free candidate TCP position in the region")
        if len(out) < n:  # pragma: no cover
            out = out[np.arange(n) % len(out)]
        return out[:n]

    return sample


def _interval(lo, hi, rng, size):
    """Uniform in [lo, hi] element-wise; the midpoint where the interval is empty."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    empty = hi < lo
    mid = (lo + hi) / 2
    lo, hi = np.where(empty, mid, lo), np.where(empty, mid, hi)
    return lo + (hi - lo) * rng.uniform(size=size)


def sample_horizontal(
    rng: np.random.Generator, n: int, region: Region, yaw_range: float, roll_range: float = 0.0, clearance: float = 0.04
) -> np.ndarray:
    """TCP poses inside a pocket, approaching horizontally.

    ``region`` is the pocket interior; its local +x points from the open front (local
    x = -hx) towards the back. The approach (TCP z) is the region's +x turned by
    ``U(±yaw_range)`` about the vertical; the TCP x axis points down, turned by ``U(±roll_range)``
    about the approach. The TCP keeps ``clearance`` from every pocket face, and where the pocket
    allows, the hand and the wrist behind it stay clear of the side walls, floor and ceiling."""
    hx, hy, hz = region.half_extents
    theta = rng.uniform(-yaw_range, yaw_range, n)
    roll = rng.uniform(-roll_range, roll_range, n)
    depth = _interval(clearance, 2 * hx - clearance, rng, n)  # from the front face

    def needs(theta):
        c, s = np.cos(theta), np.abs(np.sin(theta))
        reach_back = np.minimum(0.25, depth / np.maximum(c, 1e-3))
        half_w = HAND_HALF_WIDTH * c * np.abs(np.cos(roll)) + HAND_HALF_THICKNESS * np.abs(np.sin(roll)) + 0.02
        return reach_back, half_w, half_w + s * reach_back  # lateral room on the leaning side

    for _ in range(3):  # turn the approach straighter where the pocket is too narrow for it
        reach_back, half_w, side = needs(theta)
        tight = side > hy - clearance
        if not tight.any():
            break
        theta = np.where(tight, theta / 2, theta)
    reach_back, half_w, _ = needs(theta)
    c, sn = np.cos(theta), np.sin(theta)
    lean = -sn * reach_back  # lateral offset of the wrist relative to the TCP
    lo = np.minimum(0.0, lean) - half_w
    hi = np.maximum(0.0, lean) + half_w
    y = _interval(-hy + np.maximum(clearance, -lo), hy - np.maximum(clearance, hi), rng, n)
    half_v = (
        np.maximum(WRIST_RADIUS, HAND_HALF_THICKNESS * np.abs(np.cos(roll)) + HAND_HALF_WIDTH * np.abs(np.sin(roll)))
        + 0.01
    )
    z = _interval(-hz + np.maximum(clearance, half_v), hz - np.maximum(clearance, half_v), rng, n)
    local = np.stack([-hx + depth, y, z], axis=-1)
    zl = np.stack([c, sn, np.zeros(n)], axis=-1)
    down = np.tile([0.0, 0.0, -1.0], (n, 1))
    R_local = frames_from_zx(zl, down)
    # roll about the approach: R = R0 @ Rz(roll)
    R_local = R_local @ rotz(roll)
    Rw = region.frame.R
    return poses(Rw[None] @ R_local, region.frame.point(local))


def sample_top_down(
    rng: np.random.Generator,
    n: int,
    region: Region,
    yaw_range: float,
    tilt_max: float = 0.0,
    clearance: float = 0.03,
    floor_clearance: float = 0.03,
    top_clearance: float = 0.01,
    floor_height: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """TCP poses inside an open-top container, approaching from above.

    ``region`` is the container interior (its bottom is the floor, its top the rim). The TCP z
    axis points down, tilted by at most ``tilt_max``; the hand's long axis (TCP y) is aligned
    with the region's longer horizontal side, turned by ``U(±yaw_range)``. Where the hand fits
    between the walls the TCP may go down to the floor (``floor_clearance`` above it, or above
    ``floor_height(xy_local)`` where given); otherwise it stays near the rim with the hand above
    it. The TCP keeps ``clearance`` from the walls and ``top_clearance`` below the rim."""
    hx, hy, hz = region.half_extents
    psi0 = 0.0 if hy >= hx else np.pi / 2  # TCP y = (sin ψ, -cos ψ): ψ = 0 puts the hand along y
    psi = psi0 + rng.uniform(-yaw_range, yaw_range, n)
    c, s = np.abs(np.cos(psi)), np.abs(np.sin(psi))
    hand_x = HAND_HALF_THICKNESS * c + HAND_HALF_WIDTH * s + 0.01
    hand_y = HAND_HALF_THICKNESS * s + HAND_HALF_WIDTH * c + 0.01
    fing_x = FINGER_HALF_THICKNESS * c + FINGER_HALF_WIDTH * s + 0.01
    fing_y = FINGER_HALF_THICKNESS * s + FINGER_HALF_WIDTH * c + 0.01
    fits = (hand_x + clearance <= hx) & (hand_y + clearance <= hy)
    # where the hand does not fit, only the fingers (plus 3 cm) must clear the walls
    mx = np.maximum(clearance, np.where(fits, hand_x, np.minimum(hand_x, fing_x + 0.03)))
    my = np.maximum(clearance, np.where(fits, hand_y, np.minimum(hand_y, fing_y + 0.03)))
    x = _interval(-hx + mx, hx - mx, rng, n)
    y = _interval(-hy + my, hy - my, rng, n)
    floor = np.full(n, -hz)
    if floor_height is not None:
        floor = np.maximum(floor, floor_height(np.stack([x, y], axis=-1)))
    z_top = hz - top_clearance
    near_rim = hz - FINGER_LENGTH + 0.01  # lowest TCP with the hand body above the rim
    z_lo = np.where(fits, floor + floor_clearance, np.maximum(floor + floor_clearance, near_rim))
    z = _interval(np.minimum(z_lo, z_top), z_top, rng, n)
    local = np.stack([x, y, z], axis=-1)
    # approach: straight down, tilted by up to tilt_max towards a random azimuth
    tilt = tilt_max * np.sqrt(rng.uniform(size=n))
    az = rng.uniform(-np.pi, np.pi, n)
    zl = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)], axis=-1)
    xl = np.stack([np.cos(psi), np.sin(psi), np.zeros(n)], axis=-1)
    R_local = frames_from_zx(zl, xl)
    Rw = region.frame.R
    return poses(Rw[None] @ R_local, region.frame.point(local))
