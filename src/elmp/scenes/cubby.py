"""Cubby (MπNets-style): a 2×2 open-front shelf in front of the robot.

As MπNets / the paper: left y = U(0.7 ± 0.1), right y = U(-0.7 ± 0.1), bottom z = U(0.2 ± 0.1),
front x = U(0.55 ± 0.1), back = front + U(0.35 ± 0.2), top z = U(0.7 ± 0.1), middle shelf
z = U(0.45 ± 0.1), middle wall y = U(0 ± 0.1), board thickness U(0.02 ± 0.01), and the whole
cubby turned by U(±π/18) about the vertical through its centre. Boards are thin boxes centred on
those coordinates (the back wall reaches the floor). The middle shelf and the middle wall are
two segments each (``cubby_shelf_left/right``, ``cubby_wall_top/bottom``), so that one segment
can be removed.

Pockets: 0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right (left = +y). Start and goal are
two different pockets with a clear height ≥ 0.14 m (or the taller row's two when fewer qualify). Variant
``merged`` (w.p. 0.5): the goal is a neighbour of the start and the segment between them is
removed; otherwise ``standard``.

Candidate poses (goal pocket for the targets, start pocket for the starts): TCP inside the pocket
≥ 4 cm from its faces, approach horizontal along the cubby's +x turned by U(±π/4) about the
vertical (as MπNets), TCP x axis pointing down.
"""

from __future__ import annotations

import numpy as np

from elmp.scenes.base import (
    EnvironmentSample,
    YawFrame,
    box_from_bounds,
    draw_seed,
    filtered,
    make_scene,
    sample_horizontal,
    uniform_around,
)

ENV = "cubby"
MIN_POCKET_HEIGHT = 0.14
YAW_RANGE = np.pi / 4
CLEARANCE = 0.04
#: (pocket a, pocket b) -> the segment between them
SEPARATORS = {
    (0, 1): "cubby_wall_top",
    (2, 3): "cubby_wall_bottom",
    (0, 2): "cubby_shelf_left",
    (1, 3): "cubby_shelf_right",
}


def neighbours(i: int) -> list[int]:
    return sorted({b for a, b in SEPARATORS if a == i} | {a for a, b in SEPARATORS if b == i})


def separator(a: int, b: int) -> str | None:
    return SEPARATORS.get((min(a, b), max(a, b)))


def build(seed: int) -> EnvironmentSample:
    rng = np.random.default_rng(seed)
    left = uniform_around(rng, 0.7, 0.1)
    right = uniform_around(rng, -0.7, 0.1)
    bottom = uniform_around(rng, 0.2, 0.1)
    front = uniform_around(rng, 0.55, 0.1)
    back = front + uniform_around(rng, 0.35, 0.2)
    top = uniform_around(rng, 0.7, 0.1)
    mid_z = uniform_around(rng, 0.45, 0.1)
    mid_y = uniform_around(rng, 0.0, 0.1)
    t = uniform_around(rng, 0.02, 0.01)
    yaw = uniform_around(rng, 0.0, np.pi / 18)

    cx, cy = (front + back) / 2, (left + right) / 2
    F = YawFrame((cx, cy, 0.0), yaw)
    x0, x1 = front - cx, back - cx  # local front / back (boards centred on these)
    yl, yr, ym = left - cy, right - cy, mid_y - cy
    h = t / 2
    boards = {
        "cubby_back": ((x1 - h, yr - h, 0.0), (x1 + h, yl + h, top + h)),
        "cubby_bottom": ((x0, yr, bottom - h), (x1, yl, bottom + h)),
        "cubby_top": ((x0, yr, top - h), (x1, yl, top + h)),
        "cubby_right": ((x0, yr - h, bottom - h), (x1, yr + h, top + h)),
        "cubby_left": ((x0, yl - h, bottom - h), (x1, yl + h, top + h)),
        "cubby_shelf_left": ((x0, ym, mid_z - h), (x1, yl, mid_z + h)),
        "cubby_shelf_right": ((x0, yr, mid_z - h), (x1, ym, mid_z + h)),
        "cubby_wall_top": ((x0, ym - h, mid_z), (x1, ym + h, top)),
        "cubby_wall_bottom": ((x0, ym - h, bottom), (x1, ym + h, mid_z)),
    }
    # pocket interiors (local frame): x from the open front to the back wall's face
    cols = [(ym + h, yl - h), (yr + h, ym - h)]  # left, right
    rows = [(mid_z + h, top - h), (bottom + h, mid_z - h)]  # top, bottom
    pockets = []
    for r, (z0, z1) in enumerate(rows):
        for c, (y0, y1) in enumerate(cols):
            pockets.append(F.region((x0, y0, z0), (x1 - h, y1, z1), f"pocket_{2 * r + c}"))
    usable = [i for i, p in enumerate(pockets) if 2 * p.half_extents[2] >= MIN_POCKET_HEIGHT]
    if len(usable) < 2:  # both rows low (rare): use the taller row (>= 0.12 m always)
        usable = [0, 1] if rows[0][1] - rows[0][0] >= rows[1][1] - rows[1][0] else [2, 3]

    merged = bool(rng.uniform() < 0.5)
    start = int(rng.choice(usable))
    if merged:
        options = [j for j in neighbours(start) if j in usable]
        if not options:  # the other usable pockets are not neighbours of this one: pick one that has
            starts = [i for i in usable if any(j in usable for j in neighbours(i))]
            start = int(rng.choice(starts))
            options = [j for j in neighbours(start) if j in usable]
    else:
        options = [j for j in usable if j != start]
    goal = int(rng.choice(options))
    removed = separator(start, goal) if merged else None

    obstacles = [box_from_bounds(F, lo, hi, name) for name, (lo, hi) in boards.items() if name != removed]
    scene = make_scene(
        ENV,
        seed,
        "merged" if merged else "standard",
        obstacles,
        pockets=[p.to_dict() for p in pockets],
        start_pocket=start,
        goal_pocket=goal,
        removed=removed,
        start_region=pockets[start].to_dict(),
        goal_region=pockets[goal].to_dict(),
    )

    def in_pocket(region):
        return lambda r, n: sample_horizontal(r, n, region, YAW_RANGE, 0.0, CLEARANCE)

    return EnvironmentSample(
        ENV, scene, filtered(in_pocket(pockets[goal]), obstacles), filtered(in_pocket(pockets[start]), obstacles)
    )


def sample(rng: np.random.Generator) -> EnvironmentSample:
    return build(draw_seed(rng))
