"""Plan a problem set, verify every result, and audit every claimed success independently.

    python reports/verification/audit.py PROBLEMS.json --planner policy [--n 20] [--start 0]
        [--checkpoint CKPT] [--json OUT.json]
    python reports/verification/audit.py PROBLEMS.json --trajectories TRAJS.json   # audit saved results

Each planned path goes through what `elmp plan` does (verification with step bounding, timing);
every path whose `success` is true is then re-checked by :mod:`elmp.verification.audit` (pybullet's
meshes on TOPP-RA's spline, <= 0.005 rad per joint between samples). Prints the counts and the
false successes (claimed free, found colliding), and the verification's time per path.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("problems")
    ap.add_argument("--planner", default="hybrid")
    ap.add_argument("--checkpoint")
    ap.add_argument("--n", type=int)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json")
    ap.add_argument("--all", action="store_true", help="audit failed paths too")
    ap.add_argument(
        "--trajectories", help="audit the results in this file (evaluate --trajectories) instead of planning"
    )
    args = ap.parse_args(argv)

    import elmp
    from elmp.verification.audit import audit_path
    from elmp.verification.bullet import BulletWorld

    problems = elmp.load_problems(args.problems)
    problems = list(problems)[args.start : None if args.n is None else args.start + args.n]
    t0 = time.perf_counter()
    if args.trajectories:
        from elmp.viz.scene_data import load_trajectories

        by_id = {t.problem_id: t for t in load_trajectories(args.trajectories)}
        problems = [p for p in problems if p.id in by_id]
        trajs = [by_id[p.id] for p in problems]
        args.planner = trajs[0].planner if trajs else args.planner
    else:
        trajs = elmp.plan_many(problems, planner=args.planner, checkpoint=args.checkpoint, seed=args.seed)
    wall = time.perf_counter() - t0
    rows = []
    with BulletWorld() as world:
        for p, t in zip(problems, trajs):
            ex = t.extras
            row = {
                "id": p.id,
                "status": ex.get("status"),
                "success": bool(ex.get("success")),
                "stage": ex.get("stage"),
                "max_joint_step_rad": ex.get("max_joint_step_rad"),
                "waypoints": len(t.configurations),
                "densified_from": ex.get("densified_from"),
            }
            if ex.get("has_trajectory", True) and (row["success"] or args.all):
                a = audit_path(world, p, t.configurations)
                row.update(audit_env_m=a.env, audit_self_m=a.self, audit_collides=a.collides, audit_samples=a.n)
            rows.append(row)
    ok = [r for r in rows if r["success"]]
    false = [r for r in ok if r.get("audit_collides")]
    print(
        f"{args.planner} on {len(rows)} problems of {args.problems}: {len(ok)} verified successes, "
        f"{len(false)} found colliding by the audit (pybullet, <= 0.005 rad per joint); "
        f"{'read' if args.trajectories else 'plan + verify + time'} {wall:.1f} s, audit {time.perf_counter() - t0 - wall:.0f} s"
    )
    for r in false:
        print(
            f"  FALSE SUCCESS {r['id']}: env {r['audit_env_m'] * 1000:.2f} mm, self {r['audit_self_m'] * 1000:.2f} mm"
        )
    if args.all:
        missed = [
            r
            for r in rows
            if not r["success"]
            and r["status"] in ("env_collision", "self_collision")
            and "audit_collides" in r
            and not r["audit_collides"]
        ]
        print(
            f"  verified as colliding but free in the audit: {len(missed)} "
            f"(closest env {min([r['audit_env_m'] for r in missed], default=np.inf) * 1000:.2f} mm)"
        )
    steps = [r["max_joint_step_rad"] for r in rows if r["max_joint_step_rad"] is not None]
    print(
        f"  largest joint step between waypoints: {max(steps, default=0):.3f} rad; "
        f"{sum(r['densified_from'] is not None for r in rows)} paths densified"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"problems": args.problems, "planner": args.planner, "rows": rows}, f, indent=1, default=float)
    return 1 if false else 0


if __name__ == "__main__":
    sys.exit(main())
