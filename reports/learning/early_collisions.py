"""The network alone's collisions in its first steps: which problems of a set its records say
collide within the first ``K`` waypoints, rolled out again (the network alone), each path checked
as a polyline and as the executed spline, with the first steps' largest joint motion.

    python reports/learning/early_collisions.py PROBLEMS.json RECORDS.jsonl [CKPT] [--k 3]"""

import argparse
import json

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("problems"), ap.add_argument("records"), ap.add_argument("checkpoint", nargs="?")
    ap.add_argument("--k", type=int, default=3)
    a = ap.parse_args()
    from elmp.planning.registry import get_planner
    from elmp.problems.io import load_problems
    from elmp.verification.collision import check_trajectory
    from elmp.verification.verify import prepared

    recs = {r["problem_id"]: r for r in map(json.loads, open(a.records))}

    def early(r):
        i = r["collision"]["first_env_index"] if r.get("env_collision") else None
        return i is not None and i <= a.k

    ps = [p for p in load_problems(a.problems).problems if p.id in recs and early(recs[p.id])]
    print(f"{len(ps)} of {len(recs)} problems collide within the first {a.k} waypoints")
    if not ps:
        return
    for p, t in zip(ps, get_planner("network", a.checkpoint, batch_size=len(ps), threads=1).plan_many(ps)):
        q = np.asarray(prepared(p, t).configurations)
        kinds = {k: check_trajectory(p, q, path_kind=k) for k in ("linear", "spline")}
        steps = np.abs(np.diff(np.asarray(t.configurations)[: a.k + 1], axis=0)).max(1)
        print(p.id, {k: (c.env, c.first_env_index) for k, c in kinds.items()}, "first steps' largest joint motion",
              np.round(steps, 3))  # fmt: skip


if __name__ == "__main__":
    main()
