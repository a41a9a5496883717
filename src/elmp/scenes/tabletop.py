"""Tabletop (MπNets-style): a front table, optionally an L-shaped side table, 3–15 objects.

Tables (as MπNets / the paper): height U(0, 0.4) w.p. 0.65 else 0 (a 2 cm slab whose top is at that height);
front table x from U(0.275, 0.375) to U(1.275, 1.375), y from U(-0.75, -0.55) (U(-1.0, -0.75)
with a side table) to U(1.5, 1.65), of which the first 55–65 % in y (``table_front``) carries
objects and the rest (``table_front_free``) stays clear; side table (w.p. 0.5) on the robot's
right from the front table's edge to y = U(-0.325, -0.275), x from the front table's front edge
back by U(0.3, 1.375), its front 55–65 % (``table_side``) carrying objects.

Objects ``object_<i>``: 3–15, each w.p. 0.3 a vertical cylinder (r 0.05–0.15, h 0.05–0.35),
else a box (x, y sizes 0.05–0.15, z 0.05–0.35, yaw U(0, π/2)), standing on a task table with
its centre on it, ≥ 5 cm from every other object (bounding circles), clear of the robot base.

Targets: a point on a task table within 0.8 m (horizontally) of the robot base, raised onto an
object's top where it falls within 1 cm of one, then 1–12 cm above it (denser near the surface);
TCP rpy = (U(3π/4, 5π/4), U(±π/8), U(±π/2)), i.e. pointing down (the approach within 49.2° of vertical).
Starts: ``None`` (neutral configuration + noise).
"""

from __future__ import annotations

import numpy as np

from elmp.scenes.base import (
    KEEPOUT_HALF_XY,
    KEEPOUT_MARGIN,
    EnvironmentSample,
    box,
    cylinder,
    draw_seed,
    filtered,
    make_scene,
    poses,
    rpy_matrices,
)

ENV = "tabletop"
MIN_GAP = 0.05  # between objects
REACH = 0.8  # targets lie within this horizontal distance of the robot base


def _table(x0, x1, y0, y1, top, name):
    """A table slab from z = -0.02 up to ``top``."""
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, (top - 0.02) / 2)
    return box(centre, ((x1 - x0) / 2, (y1 - y0) / 2, (top + 0.02) / 2), 0.0, name)


def _circle_clear_of_keepout(xy, r) -> bool:
    m = KEEPOUT_HALF_XY + KEEPOUT_MARGIN
    q = np.clip(xy, -m, m)
    return bool(np.hypot(*(xy - q)) > r)


def build(seed: int) -> EnvironmentSample:
    rng = np.random.default_rng(seed)
    top = float(rng.uniform(0.0, 0.4)) if rng.uniform() < 0.65 else 0.0
    fx0, fx1 = rng.uniform(0.275, 0.375), rng.uniform(1.275, 1.375)
    fy1 = rng.uniform(1.5, 1.65)
    has_side = bool(rng.uniform() < 0.5)
    fy0 = rng.uniform(-1.0, -0.75) if has_side else rng.uniform(-0.75, -0.55)
    split = fy0 + rng.uniform(0.55, 0.65) * (fy1 - fy0)
    tables = [_table(fx0, fx1, fy0, split, top, "table_front"), _table(fx0, fx1, split, fy1, top, "table_front_free")]
    task = [(fx0, fx1, fy0, split)]  # (x0, x1, y0, y1) of the tables that carry objects
    if has_side:
        sy1 = rng.uniform(-0.325, -0.275)
        sx0 = fx0 - rng.uniform(0.3, 1.375)
        ssplit = fx0 - rng.uniform(0.55, 0.65) * (fx0 - sx0)
        tables += [
            _table(ssplit, fx0, fy0, sy1, top, "table_side"),
            _table(sx0, ssplit, fy0, sy1, top, "table_side_free"),
        ]
        task.append((ssplit, fx0, fy0, sy1))
    task_arr = np.asarray(task)
    areas = (task_arr[:, 1] - task_arr[:, 0]) * (task_arr[:, 3] - task_arr[:, 2])
    p_table = areas / areas.sum()

    def points_on_tables(r, n):
        k = r.choice(len(task_arr), size=n, p=p_table)
        t = task_arr[k]
        return np.stack([r.uniform(t[:, 0], t[:, 1]), r.uniform(t[:, 2], t[:, 3])], axis=-1)

    n_obj = int(rng.integers(3, 16))
    centres = np.zeros((0, 2))
    radii = np.zeros(0)
    objects = []
    shapes = []  # for the targets: (kind, centre xy, yaw, half xy / radius, top z)
    for xy in points_on_tables(rng, 30 * n_obj):
        if len(objects) >= n_obj:
            break
        is_cyl = rng.uniform() < 0.3
        height = rng.uniform(0.05, 0.35)
        if is_cyl:
            size = np.array([rng.uniform(0.05, 0.15)])
            r_min = 0.05
        else:
            size = rng.uniform(0.025, 0.075, 2)  # half x, half y
            yaw = rng.uniform(0.0, np.pi / 2)
            r_min = float(np.hypot(0.025, 0.025))
        R = float(size[0]) if is_cyl else float(np.hypot(*size))
        room = np.inf if len(objects) == 0 else float(np.min(np.hypot(*(centres - xy).T) - radii - MIN_GAP))
        if room < R:  # shrink the object to fit, as MπNets does, down to the minimum size
            if room < r_min:
                continue
            size = size * (room / R) * 0.999
            R = float(size[0]) if is_cyl else float(np.hypot(*size))
            if not is_cyl and size.min() < 0.025:
                continue
        if not _circle_clear_of_keepout(xy, R):
            continue
        centre = (xy[0], xy[1], top + height / 2)
        name = f"object_{len(objects)}"
        if is_cyl:
            objects.append(cylinder(centre, size[0], height, 0.0, name))
            shapes.append((0, xy, 0.0, np.array([size[0], size[0]]), top + height))
        else:
            objects.append(box(centre, (size[0], size[1], height / 2), yaw, name))
            shapes.append((1, xy, yaw, size, top + height))
        centres = np.vstack([centres, xy])
        radii = np.append(radii, R)

    obstacles = tables + objects
    scene = make_scene(
        ENV,
        seed,
        "L" if has_side else "I",
        obstacles,
        table_top=top,
        task_tables=[list(map(float, t)) for t in task],
        n_objects=len(objects),
    )

    def surface_height(xy):
        """Table top, or an object's top where xy lies within 1 cm of its footprint."""
        h = np.full(len(xy), top)
        for kind, c, yaw, half, ztop in shapes:
            d = xy - c
            if kind == 0:
                dist = np.hypot(d[:, 0], d[:, 1]) - half[0]
            else:
                cy, sy = np.cos(yaw), np.sin(yaw)
                loc = np.stack([cy * d[:, 0] + sy * d[:, 1], -sy * d[:, 0] + cy * d[:, 1]], axis=-1)
                q = np.abs(loc) - half
                dist = np.hypot(*np.maximum(q, 0.0).T) + np.minimum(q.max(axis=1), 0.0)
            h = np.where(dist <= 0.01, np.maximum(h, ztop), h)
        return h

    def draw(r, n):
        xy = points_on_tables(r, 3 * n)
        xy = xy[np.hypot(xy[:, 0], xy[:, 1]) <= REACH][:n]  # the rest of the tables is out of reach
        n = len(xy)
        z = surface_height(xy) + 0.01 + (1.0 - np.sqrt(r.uniform(size=n))) * 0.11
        R = rpy_matrices(
            r.uniform(3 * np.pi / 4, 5 * np.pi / 4, n),
            r.uniform(-np.pi / 8, np.pi / 8, n),
            r.uniform(-np.pi / 2, np.pi / 2, n),
        )
        return poses(R, np.column_stack([xy, z]))

    return EnvironmentSample(ENV, scene, filtered(draw, obstacles), None)


def sample(rng: np.random.Generator) -> EnvironmentSample:
    return build(draw_seed(rng))
