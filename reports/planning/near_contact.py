"""A near-contact goal set: held-out hard problems whose goal is moved until the robot or tool
is 0–5 mm from an obstacle — grasp, insertion and tool-contact poses, which the planning issue
asks the planners to solve at >= 99 % of those the mesh checker accepts.

Sampled goals are rarely that close (median ~4 cm on the hard sets), so each is made so: the
closest robot/tool-to-obstacle pair at the goal (pybullet's signed distance between collision
shapes) gives a direction; the target is translated along it by a bisection until the clearance
hits a value drawn uniformly in [0.5, max] mm, with a fresh analytic IK solution (nearest the
original goal configuration) at every step. A problem is kept when its goal is free by the mesh
checker. The clearance is stored in ``extras.goal_clearance_m``.

    python reports/planning/near_contact.py --n-per-env 40 --seed 9400 --out runs/sets/near-contact.json
    elmp evaluate --problems runs/sets/near-contact.json --planner rrtconnect --json ...

Seeds 9400–9402 (tabletop, cubby, dresser) are in the held-out range: never trained on.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np


def closest(world, q) -> tuple[float, np.ndarray, np.ndarray]:
    """(signed distance, point on robot/tool, point on obstacle) of the closest env pair at q."""
    pb, cid = world.pb, world.cid
    world.set_configuration(q, world.tcp_poses(q[None])[0])
    best = (np.inf, None, None)
    for ob in world.obstacle_bodies:
        for body, skip in [(world.body, world.static_links)] + [(t, frozenset()) for t in world.tool_bodies]:
            for c in pb.getClosestPoints(bodyA=body, bodyB=ob, distance=0.3, physicsClientId=cid):
                if c[3] not in skip and c[8] < best[0]:
                    best = (c[8], np.asarray(c[5]), np.asarray(c[6]))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-per-env", type=int, default=40, help="hard problems sampled per scene family")
    ap.add_argument("--seed", type=int, default=9400, help="base seed: family k uses seed + k")
    ap.add_argument("--max-clearance", type=float, default=0.005, help="m")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()

    from elmp.problems.io import ProblemSet, save_problems
    from elmp.problems.sampling import ProblemSampler, sample_problem_at
    from elmp.robot.ik import panda_ik
    from elmp.types import Pose
    from elmp.verification.bullet import BulletWorld
    from elmp.verification.collision import check_configurations

    sampler = ProblemSampler()
    robot = sampler.robot
    rng = np.random.default_rng(args.seed)
    kept, seen, why = [], 0, {"no_goal": 0, "far": 0, "no_ik": 0, "missed": 0, "mesh_collision": 0}
    with BulletWorld() as world:
        for k, env in enumerate(("tabletop", "cubby", "dresser")):
            for i in range(args.n_per_env):
                p = sample_problem_at(env, args.seed + k, i, "random", True, sampler)
                seen += 1
                if p.goal_configuration is None:
                    why["no_goal"] += 1
                    continue
                world.set_problem(p.scene, p.tool)
                g0 = np.asarray(p.goal_configuration)
                d0, pa, pb_ = closest(world, g0)
                if not 0.0 < d0 < 0.15:
                    why["far"] += 1
                    continue
                want = rng.uniform(0.0005, args.max_clearance)
                n = (pb_ - pa) / max(np.linalg.norm(pb_ - pa), 1e-9)
                T0 = world.tcp_poses(g0[None])[0]
                lo, hi, best = 0.0, d0 + 0.002, None
                for _ in range(18):  # bisection on the translation along n
                    mid = 0.5 * (lo + hi)
                    T = T0.copy()
                    T[:3, 3] += mid * n
                    sols = panda_ik(robot, T, [g0[6]])
                    if not len(sols):
                        hi = mid
                        continue
                    g = sols[np.argmin(np.abs(sols - g0).sum(axis=1))]
                    d, _, _ = closest(world, g)
                    if abs(d - want) < 0.0002:
                        best = (g, T, d)
                        break
                    lo, hi = (mid, hi) if d > want else (lo, mid)
                if best is None:
                    why["no_ik" if lo == 0.0 else "missed"] += 1
                    continue
                g, T, d = best
                target = Pose(tuple(T[:3, 3]), tuple(p.target.quaternion))
                q = dataclasses.replace(p, target=target, goal_configuration=tuple(float(x) for x in g),
                                        extras=dict(p.extras, goal_clearance_m=float(d)))  # fmt: skip
                env_hit, self_hit, _ = check_configurations(q, g[None])
                if env_hit[0] or self_hit[0]:
                    why["mesh_collision"] += 1
                    continue
                kept.append(q)
                if seen % 20 == 0:
                    print(f"{seen} sampled, {len(kept)} kept", file=sys.stderr, flush=True)
    meta = {"max_clearance_m": args.max_clearance, "seed": args.seed, "sampled": seen, "dropped": why}
    save_problems(ProblemSet(kept, extras={"near_contact": meta}), args.out)
    d = np.array([p.extras["goal_clearance_m"] for p in kept]) if kept else np.zeros(1)
    print(f"{len(kept)} of {seen} hard problems made near-contact: goal clearance {1000 * d.min():.1f}–"
          f"{1000 * d.max():.1f} mm (median {1000 * np.median(d):.1f}); dropped {why}; wrote {args.out}")  # fmt: skip


if __name__ == "__main__":
    main()
