"""Cabinet (unseen at pre-training): a tall cupboard with a vertical stack of compartments whose
hinged doors stand open at random angles.

Geometry (differs from the cubby: one column, 2–4 compartments, a plinth, doors sticking out
into the workspace, placed at an azimuth around the robot and turned to face it):
- width U(0.45, 0.8), depth U(0.3, 0.5), board thickness U(0.015, 0.025); compartment clear
  heights U(0.2, 0.32) each; w.p. 0.5 it stands on a recessed plinth of height U(0.05, 0.25);
- the front's centre lies U(0.5, 0.7) m from the robot at azimuth φ = U(±π/5); the cabinet faces
  the robot turned by U(±π/12) more. Cabinet frame: origin on the floor under the body's centre,
  local +x from the front (x = -depth/2) to the back, y across, z up;
- each compartment has one door (hinged on a random side) or, when wider than 0.55 m or w.p.
  0.3, two half-width doors hinged on both sides; thickness U(0.015, 0.022). A door is a thin box
  rotated about its vertical hinge edge by θ from closed (θ = 0, in the front plane) outwards:
  the start and goal compartments' doors by U(0.5π, 0.95π), the others' closed w.p. 0.4 else
  by U(0.1π, 0.95π);
- if anything would enter the robot-base keep-out box, the cabinet is moved away in 3 cm steps.

Compartments whose floor is at most 0.95 m high can hold targets. Candidate poses: TCP inside the
goal compartment ≥ 4 cm from its faces, approach horizontal along the cabinet's +x turned by
U(±π/5), TCP x axis down turned by U(±π/8) about the approach. Starts: in another reachable
compartment (w.p. 0.7 when there is one), else ``None``.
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
    sample_horizontal,
)

ENV = "cabinet"
MAX_FLOOR = 0.95
YAW_RANGE = np.pi / 5
ROLL_RANGE = np.pi / 8
CLEARANCE = 0.04


def _door(
    hinge_y: float,
    side: int,
    x_front: float,
    width: float,
    thick: float,
    z0: float,
    z1: float,
    theta: float,
    name: str,
) -> Part:
    """A door hinged at (x_front, hinge_y) of the cabinet frame; ``side`` = +1 when the hinge is on the +y
    edge (the closed door extends towards -y), -1 otherwise; opened by ``theta`` outwards."""
    # direction from the hinge to the free edge, and the outward normal of the closed door
    d = np.array([-np.sin(theta), -side * np.cos(theta)])
    n = np.array([side * d[1], -side * d[0]])  # (-1, 0) when closed
    c = np.array([x_front, hinge_y]) + d * width / 2 + n * thick / 2
    yaw_local = float(np.arctan2(d[1], d[0]))
    return Part(
        "box", (float(c[0]), float(c[1]), (z0 + z1) / 2), (width / 2, thick / 2, (z1 - z0) / 2), yaw_local, name
    )


def build(seed: int) -> EnvironmentSample:
    rng = np.random.default_rng(seed)
    n_comp = int(rng.integers(2, 5))
    W = rng.uniform(0.45, 0.8)
    D = rng.uniform(0.3, 0.5)
    t = rng.uniform(0.015, 0.025)
    heights = rng.uniform(0.2, 0.32, n_comp)
    plinth = float(rng.uniform(0.05, 0.25)) if rng.uniform() < 0.5 else 0.0
    r_front = rng.uniform(0.5, 0.7)
    phi = rng.uniform(-np.pi / 5, np.pi / 5)
    yaw = phi + rng.uniform(-np.pi / 12, np.pi / 12)

    # compartments (local z ranges), bottom to top
    z = plinth + t
    comps = []
    for h in heights:
        comps.append((z, z + h))
        z += h + t
    H = z  # top of the top board
    reachable = [k for k, (z0, _) in enumerate(comps) if z0 <= MAX_FLOOR]
    goal = int(rng.choice(reachable))
    others = [k for k in reachable if k != goal]
    start = int(rng.choice(others)) if others and rng.uniform() < 0.7 else None

    xf, xb = -D / 2, D / 2
    boards = []
    if plinth > 0:
        boards.append(("cabinet_plinth", (xf + 0.04, -W / 2 + 0.02, 0.0), (xb, W / 2 - 0.02, plinth)))
    boards += [
        ("cabinet_bottom", (xf, -W / 2, plinth), (xb, W / 2, plinth + t)),
        ("cabinet_top", (xf, -W / 2, H - t), (xb, W / 2, H)),
        ("cabinet_side_left", (xf, W / 2 - t, plinth), (xb, W / 2, H)),
        ("cabinet_side_right", (xf, -W / 2, plinth), (xb, -W / 2 + t, H)),
        ("cabinet_back", (xb - t, -W / 2 + t, plinth + t), (xb, W / 2 - t, H - t)),
    ]
    for k in range(n_comp - 1):
        z1 = comps[k][1]
        boards.append((f"cabinet_shelf_{k}", (xf, -W / 2 + t, z1), (xb - t, W / 2 - t, z1 + t)))

    gap = 0.003
    doors = []  # (hinge_y, side, width, z0, z1, theta, name)
    dthick = rng.uniform(0.015, 0.022)
    for k, (z0, z1) in enumerate(comps):
        lo, hi = z0 - t / 2 + gap, z1 + t / 2 - gap
        if k == 0:
            lo = plinth + gap
        if k == n_comp - 1:
            hi = H - gap
        double = W > 0.55 or rng.uniform() < 0.3
        sides = [1, -1] if double else [1 if rng.uniform() < 0.5 else -1]
        dw = (W / len(sides)) - 2 * gap
        for side in sides:
            if k in (goal, start):
                theta = rng.uniform(0.5 * np.pi, 0.95 * np.pi)
            else:
                theta = 0.0 if rng.uniform() < 0.4 else rng.uniform(0.1 * np.pi, 0.95 * np.pi)
            name = f"cabinet_door_{k}_{'l' if side > 0 else 'r'}"
            doors.append((side * W / 2, side, dw, lo, hi, float(theta), name))

    def frame(shift):
        r = r_front + shift
        front_c = np.array([r * np.cos(phi), r * np.sin(phi)])
        o = front_c + (D / 2) * np.array([np.cos(yaw), np.sin(yaw)])
        return YawFrame((float(o[0]), float(o[1]), 0.0), float(yaw))

    parts = [Part.from_bounds(lo, hi, name) for name, lo, hi in boards]
    parts += [_door(hy, side, xf, dw, dthick, lo, hi, th, name) for hy, side, dw, lo, hi, th, name in doors]
    obstacles, F = place_parts(parts, frame, step=0.03)
    regions = [
        F.region((xf, -W / 2 + t, z0), (xb - t, W / 2 - t, z1), f"compartment_{k}") for k, (z0, z1) in enumerate(comps)
    ]
    scene = make_scene(
        ENV,
        seed,
        f"{n_comp}-{'plinth' if plinth > 0 else 'floor'}",
        obstacles,
        compartments=[r.to_dict() for r in regions],
        start_compartment=start,
        goal_compartment=goal,
        start_region=None if start is None else regions[start].to_dict(),
        goal_region=regions[goal].to_dict(),
    )

    def inside(region):
        return lambda r, n: sample_horizontal(r, n, region, YAW_RANGE, ROLL_RANGE, CLEARANCE)

    starts = None if start is None else filtered(inside(regions[start]), obstacles)
    return EnvironmentSample(ENV, scene, filtered(inside(regions[goal]), obstacles), starts)


def sample(rng: np.random.Generator) -> EnvironmentSample:
    return build(draw_seed(rng))
