"""Bin (unseen at pre-training): one or two open totes to place into from above.

Geometry (differs from the training families: low open containers on the floor or on a stand,
at an azimuth around the robot, with clutter inside):
- a tote: outer size U(0.25, 0.5) × U(0.3, 0.6), wall height U(0.1, 0.3), wall thickness
  U(0.008, 0.02), bottom U(0.01, 0.02); on the floor, or (w.p. 0.5) on a pedestal of height
  U(0.1, 0.45); w.p. 0.4 a divider across its longer side at U(±15 %) of its length, as high as
  U(0.5, 1) × the walls; 0–3 small objects (boxes, cylinders, spheres; radii ≤ 4 cm, at
  most half the wall height) on its floor, apart from each other and from the walls;
- the goal tote stands U(0.45, 0.7) m from the robot at azimuth φ = U(±π/3), turned by
  φ + U(±π/4); w.p. 0.6 a second tote (the start) U(0.45, 0.7) m away, at an azimuth step from
  φ that keeps the two bounding circles 5 cm apart plus U(0, 0.5) rad; each tote is moved away
  from the robot in 2 cm steps if it would enter the keep-out box.

Candidate poses: TCP inside the tote (in one compartment of a divided tote), above its floor and
objects and below the rim, approach down tilted by ≤ π/12, hand along the longer side turned by
U(±π/3). Starts: the same in the second tote, or ``None`` without one.
"""

from __future__ import annotations

import numpy as np

from elmp.scenes.base import (
    EnvironmentSample,
    Part,
    Region,
    YawFrame,
    draw_seed,
    filtered,
    make_scene,
    obb_intersects_aabb,
    place_parts,
    sample_top_down,
)

ENV = "bin"
YAW_RANGE = np.pi / 3
TILT_MAX = np.pi / 12


class _Tote:
    """One tote's geometry in its own frame (origin on the floor under its centre)."""

    def __init__(self, rng: np.random.Generator, name: str):
        self.name = name
        self.lx, self.ly = rng.uniform(0.25, 0.5), rng.uniform(0.3, 0.6)
        self.hw = rng.uniform(0.1, 0.3)
        self.wt = rng.uniform(0.008, 0.02)
        self.bt = rng.uniform(0.01, 0.02)
        self.base = float(rng.uniform(0.1, 0.45)) if rng.uniform() < 0.5 else 0.0
        lx, ly, wt, z0, z1 = self.lx / 2, self.ly / 2, self.wt, self.base, self.base + self.hw
        b = []
        if self.base > 0:
            b.append((f"{name}_stand", (-lx + 0.02, -ly + 0.02, 0.0), (lx - 0.02, ly - 0.02, z0)))
        b += [
            (f"{name}_bottom", (-lx, -ly, z0), (lx, ly, z0 + self.bt)),
            (f"{name}_wall_xp", (lx - wt, -ly, z0), (lx, ly, z1)),
            (f"{name}_wall_xn", (-lx, -ly, z0), (-lx + wt, ly, z1)),
            (f"{name}_wall_yp", (-lx + wt, ly - wt, z0), (lx - wt, ly, z1)),
            (f"{name}_wall_yn", (-lx + wt, -ly, z0), (lx - wt, -ly + wt, z1)),
        ]
        # interior
        self.lo = np.array([-lx + wt, -ly + wt, z0 + self.bt])
        self.hi = np.array([lx - wt, ly - wt, z1])
        self.cells = [(self.lo.copy(), self.hi.copy())]
        self.divider = None
        axis = 1 if self.ly >= self.lx else 0  # the longer side
        length = self.hi[axis] - self.lo[axis]
        if length >= 0.3 and rng.uniform() < 0.4:
            s = rng.uniform(-0.15, 0.15) * length
            hd = self.hw * rng.uniform(0.5, 1.0)
            dlo, dhi = self.lo.copy(), self.hi.copy()
            dlo[axis], dhi[axis] = s - wt / 2, s + wt / 2
            dhi[2] = z0 + hd
            b.append((f"{name}_divider", tuple(dlo), tuple(dhi)))
            a_hi, b_lo = self.hi.copy(), self.lo.copy()
            a_hi[axis], b_lo[axis] = s - wt / 2, s + wt / 2
            self.cells = [(self.lo.copy(), a_hi), (b_lo, self.hi.copy())]
            self.divider = (axis, s)
        self.boards = b
        # small objects on the floor: (kind, centre (3,), size, bounding radius, top z)
        self.objects = []
        floor = self.lo[2]
        for _ in range(int(rng.integers(0, 4))):
            kind = int(rng.integers(0, 3))  # 0 box, 1 cylinder, 2 sphere
            h = rng.uniform(0.03, 0.5 * self.hw)
            if kind == 0:
                size = np.array([rng.uniform(0.015, 0.04), rng.uniform(0.015, 0.04), h / 2])
                rad, top = float(np.hypot(size[0], size[1])), floor + h
                yaw = rng.uniform(0, np.pi)
            elif kind == 1:
                size = np.array([rng.uniform(0.015, 0.04), h])
                rad, top, yaw = float(size[0]), floor + h, 0.0
            else:
                size = np.array([rng.uniform(0.015, min(0.04, 0.25 * self.hw))])
                rad, top, yaw = float(size[0]), floor + 2 * size[0], 0.0
            xy = rng.uniform(self.lo[:2] + rad + 0.01, self.hi[:2] - rad - 0.01)
            if self.divider is not None and abs(xy[self.divider[0]] - self.divider[1]) < rad + wt / 2 + 0.01:
                continue
            if any(np.hypot(*(xy - o[1][:2])) < rad + o[3] + 0.01 for o in self.objects):
                continue
            c = np.array([xy[0], xy[1], (floor + top) / 2])
            self.objects.append((kind, c, size, rad, top, yaw, f"{name}_object_{len(self.objects)}"))

    def parts(self) -> list[Part]:
        out = [Part.from_bounds(lo, hi, n) for n, lo, hi in self.boards]
        for kind, c, size, _, _, yaw, n in self.objects:
            kind_name = ("box", "cylinder", "sphere")[kind]
            out.append(Part(kind_name, tuple(float(v) for v in c), tuple(float(v) for v in size), float(yaw), n))
        return out

    @property
    def radius(self) -> float:
        """Radius of the footprint's bounding circle."""
        return float(np.hypot(self.lx / 2, self.ly / 2))

    def footprint(self) -> np.ndarray:
        return np.array([self.lx / 2, self.ly / 2])


def _place(tote: _Tote, r0: float, phi: float, yaw: float):
    """Primitives and frame of ``tote`` at distance r0 / azimuth phi, pushed clear of the base."""

    def frame(shift):
        r = r0 + shift
        return YawFrame((float(r * np.cos(phi)), float(r * np.sin(phi)), 0.0), float(yaw))

    return place_parts(tote.parts(), frame)


def _overlap(F1: YawFrame, t1: _Tote, F2: YawFrame, t2: _Tote, gap: float = 0.05) -> bool:
    c = F1.to_local(F2.origin)
    R = F1.R.T @ F2.R
    h2 = np.r_[t2.footprint() + gap / 2, 1.0]
    h1 = t1.footprint() + gap / 2
    return obb_intersects_aabb(c, R, h2, [-h1[0], -h1[1], c[2] - 1], [h1[0], h1[1], c[2] + 1])


def _cell_region(tote: _Tote, F: YawFrame, rng: np.random.Generator) -> tuple[Region, int]:
    k = int(rng.integers(len(tote.cells)))
    lo, hi = tote.cells[k]
    return F.region(lo, hi, f"{tote.name}_cell_{k}"), k


def _floor_height(tote: _Tote, F: YawFrame, region: Region):
    """xy in the region's frame -> top (region-local z) of any object under it, else -inf."""
    offset = F.to_local(region.center)  # region centre in the tote frame (same yaw)

    def height(xy_local):
        xy = xy_local + offset[:2]
        h = np.full(len(xy), -np.inf)
        for _, c, _, rad, top, _, _ in tote.objects:
            near = np.hypot(xy[:, 0] - c[0], xy[:, 1] - c[1]) <= rad + 0.02
            h = np.where(near, np.maximum(h, top - offset[2]), h)
        return h

    return height


def build(seed: int) -> EnvironmentSample:
    rng = np.random.default_rng(seed)
    goal_tote = _Tote(rng, "bin_goal")
    phi1 = rng.uniform(-np.pi / 3, np.pi / 3)
    prims1, F1 = _place(goal_tote, rng.uniform(0.45, 0.7), phi1, phi1 + rng.uniform(-np.pi / 4, np.pi / 4))
    obstacles = list(prims1)
    start_tote = F2 = None
    if rng.uniform() < 0.6:
        tote = _Tote(rng, "bin_start")
        r1 = float(np.hypot(*F1.origin[:2]))
        for _ in range(10):
            r2 = rng.uniform(0.45, 0.7)
            # azimuth step that keeps the two bounding circles (plus 5 cm) apart
            need = goal_tote.radius + tote.radius + 0.05
            step = 2 * np.arcsin(min(1.0, need / (r1 + r2))) + rng.uniform(0.0, 0.5)
            sign = 1 if rng.uniform() < 0.5 else -1
            if abs(phi1 + sign * step) > 2.0:
                sign = -sign
            phi2 = phi1 + sign * step
            prims2, F = _place(tote, r2, phi2, phi2 + rng.uniform(-np.pi / 4, np.pi / 4))
            if not _overlap(F1, goal_tote, F, tote):
                start_tote, F2 = tote, F
                obstacles += prims2
                break

    goal_region, _ = _cell_region(goal_tote, F1, rng)
    start_region = None
    if start_tote is not None:
        start_region, _ = _cell_region(start_tote, F2, rng)
    scene = make_scene(
        ENV,
        seed,
        "two_bins" if start_tote is not None else "one_bin",
        obstacles,
        goal_region=goal_region.to_dict(),
        start_region=None if start_region is None else start_region.to_dict(),
        goal_rim=float(F1.origin[2] + goal_tote.hi[2]),
        divided=goal_tote.divider is not None,
    )

    def inside(region, tote, F):
        fh = _floor_height(tote, F, region)
        return lambda r, n: sample_top_down(r, n, region, YAW_RANGE, TILT_MAX, clearance=0.03, floor_height=fh)

    targets = filtered(inside(goal_region, goal_tote, F1), obstacles)
    starts = None if start_tote is None else filtered(inside(start_region, start_tote, F2), obstacles)
    return EnvironmentSample(ENV, scene, targets, starts)


def sample(rng: np.random.Generator) -> EnvironmentSample:
    return build(draw_seed(rng))
