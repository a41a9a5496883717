"""Dresser (MπNets-style): a chest of drawers with two drawers pulled open.

As MπNets / the paper: width U(1.0 ± 0.2), depth U(0.3 ± 0.1), height U(0.7 ± 0.15), standing on the floor at
x = U(0.65 ± 0.1), y = U(0 ± 0.1), yaw U(π/2 ± π/3). Dresser frame: origin at the floor under
the body's centre, local x along the width, local +y out of the front (yaw π/2 faces the robot),
z up. The body is five 1 cm boards (bottom, top, two sides, back). Its front is cut into drawers
by recursive splitting (split probability 0.8, decayed ×0.9 per level, no split of a cell
narrower and lower than 0.3 m, the side < 0.3 m is never split, 1 cm walls); a dresser with a
single drawer is re-split.

Two drawers (start and goal) are pulled out by 90 % of their depth (0.9 × dresser depth): each
is an open-top box (front board, bottom, two sides, back). If the two overlap across the width,
the upper one is pulled out only 35–50 %, so that part of the lower one stays open from above.
Closed drawers are solid blocks filling their cells (their inside is never reachable), which
also stand in for the 1 cm walls between cells. If the dresser or an opened drawer would enter
the robot-base keep-out box, the dresser is moved away from the robot in 2 cm steps.

Candidate poses: TCP inside the accessible part of the opened drawer (in front of the dresser
face, or of the drawer above it), pointing straight down, hand along the longer side of the
opening turned by U(±π/4).
"""

from __future__ import annotations

import numpy as np

from elmp.scenes.base import (
    EnvironmentSample,
    Part,
    YawFrame,
    draw_seed,
    filtered,
    make_scene,
    place_parts,
    radial_direction,
    sample_top_down,
    uniform_around,
)

ENV = "dresser"
WALL = 0.01  # body boards and split walls
FRONT = 0.019  # drawer front board
DRAWER_WALL = 0.008
YAW_RANGE = np.pi / 4


def split_front(
    rng: np.random.Generator, width: float, height: float, prob: float = 0.8, decay: float = 0.9, min_size: float = 0.3
) -> list[tuple[float, float, float, float]]:
    """Recursive splitting of the front [-w/2, w/2] × [0, h] into drawer cells (u0, u1, v0, v1)."""
    cells: list[tuple[float, float, float, float]] = []

    def rec(u0, u1, v0, v1, p):
        w, h = u1 - u0, v1 - v0
        do_split = rng.uniform() < p and not (w < min_size and h < min_size)
        if not do_split:
            cells.append((u0, u1, v0, v1))
            return
        vertical = rng.uniform() < 0.5
        if w < min_size:
            vertical = False
        if h < min_size:
            vertical = True
        if vertical:  # a vertical wall: left / right cells
            um = (u0 + u1) / 2
            rec(u0, um - WALL / 2, v0, v1, p * decay)
            rec(um + WALL / 2, u1, v0, v1, p * decay)
        else:
            vm = (v0 + v1) / 2
            rec(u0, u1, vm + WALL / 2, v1, p * decay)
            rec(u0, u1, v0, vm - WALL / 2, p * decay)

    rec(-width / 2, width / 2, 0.0, height, prob)
    return cells


def _overlap(a, b) -> bool:
    return min(a[1], b[1]) - max(a[0], b[0]) > 1e-6


def build(seed: int) -> EnvironmentSample:
    rng = np.random.default_rng(seed)
    width = uniform_around(rng, 1.0, 0.2)
    depth = uniform_around(rng, 0.3, 0.1)
    height = uniform_around(rng, 0.7, 0.15)
    x, y = uniform_around(rng, 0.65, 0.1), uniform_around(rng, 0.0, 0.1)
    yaw = uniform_around(rng, np.pi / 2, np.pi / 3)
    cells = split_front(rng, width, height)
    while len(cells) < 2:
        cells = split_front(rng, width, height)

    # start / goal drawers: prefer (w.p. 0.85) two that do not overlap across the width
    pairs = [(i, j) for i in range(len(cells)) for j in range(len(cells)) if i != j]
    apart = [(i, j) for i, j in pairs if not _overlap(cells[i], cells[j])]
    pool = apart if apart and rng.uniform() < 0.85 else pairs
    start, goal = pool[int(rng.integers(len(pool)))]
    dd = 0.9 * depth  # drawer depth
    pull = {start: 0.9 * dd, goal: 0.9 * dd}
    lower = upper = None
    if _overlap(cells[start], cells[goal]):
        upper, lower = (start, goal) if cells[start][2] > cells[goal][2] else (goal, start)
        pull[upper] = rng.uniform(0.35, 0.5) * dd

    yf = depth / 2  # the body's front plane (local y)

    def local_boards():
        hw, hd = width / 2, depth / 2
        out = [
            ("dresser_bottom", (-hw, -hd, -WALL), (hw, hd, 0.0)),
            ("dresser_top", (-hw, -hd, height), (hw, hd, height + WALL)),
            ("dresser_side_left", (hw, -hd, -WALL), (hw + WALL, hd, height + WALL)),
            ("dresser_side_right", (-hw - WALL, -hd, -WALL), (-hw, hd, height + WALL)),
            ("dresser_back", (-hw - WALL, -hd, -WALL), (hw + WALL, -hd + WALL, height + WALL)),
        ]
        h = WALL / 2
        for k, (u0, u1, v0, v1) in enumerate(cells):
            if k in pull:
                p, dw = pull[k], DRAWER_WALL
                yb = yf + p - dd  # the drawer's back face
                name = f"drawer_{k}"
                out += [
                    (f"{name}_front", (u0, yf + p, v0), (u1, yf + p + FRONT, v1)),
                    (f"{name}_bottom", (u0, yb, v0), (u1, yf + p, v0 + dw)),
                    (f"{name}_side_a", (u0, yb, v0), (u0 + dw, yf + p, v1)),
                    (f"{name}_side_b", (u1 - dw, yb, v0), (u1, yf + p, v1)),
                    (f"{name}_back", (u0, yb, v0), (u1, yb + dw, v1)),
                ]
            else:  # closed: a block filling the cell and half of the walls around it
                out.append((f"drawer_{k}_closed", (u0 - h, -hd + WALL, v0 - h), (u1 + h, yf + FRONT, v1 + h)))
        return out

    boards = local_boards()
    direction = radial_direction((x, y))

    def frame(shift):
        return YawFrame((x + shift * direction[0], y + shift * direction[1], 0.0), yaw)

    obstacles, F = place_parts([Part.from_bounds(lo, hi, n) for n, lo, hi in boards], frame)

    def drawer_region(k):
        u0, u1, v0, v1 = cells[k]
        y1 = yf + pull[k]  # inner face of the front board
        y0 = yf + FRONT  # in front of the dresser face
        if k == lower:
            y0 = yf + pull[upper] + FRONT  # in front of the upper open drawer
        y0 = max(y0, yf + pull[k] - dd + DRAWER_WALL)
        return F.region((u0 + DRAWER_WALL, y0, v0 + DRAWER_WALL), (u1 - DRAWER_WALL, y1, v1), f"drawer_{k}")

    start_region, goal_region = drawer_region(start), drawer_region(goal)
    scene = make_scene(
        ENV,
        seed,
        "stacked" if lower is not None else "standard",
        obstacles,
        n_drawers=len(cells),
        start_drawer=start,
        goal_drawer=goal,
        start_region=start_region.to_dict(),
        goal_region=goal_region.to_dict(),
    )

    def in_drawer(region):
        return lambda r, n: sample_top_down(r, n, region, YAW_RANGE, 0.0, clearance=0.03)

    return EnvironmentSample(
        ENV, scene, filtered(in_drawer(goal_region), obstacles), filtered(in_drawer(start_region), obstacles)
    )


def sample(rng: np.random.Generator) -> EnvironmentSample:
    return build(draw_seed(rng))
