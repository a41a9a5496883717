"""Planning from point clouds alone, judged by the true primitives (issue 18's measurement).

Fresh problems (held-out seeds no benchmark set uses) have their primitives replaced by N points
sampled on the primitives' surfaces; a planner plans from the cloud (verified against the cloud),
and every path is judged again by the mesh checker against the primitives the cloud came from.

    python reports/planning/cloud_scenes.py --n-per-env 20 --points 20000 --out runs/planning/cloud.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-per-env", type=int, default=20)
    ap.add_argument("--envs", nargs="+", default=["tabletop", "cubby", "dresser"])
    ap.add_argument("--points", type=int, default=20_000)
    ap.add_argument("--planner", default="hybrid")
    ap.add_argument("--checkpoint")
    ap.add_argument("--seed", type=int, default=9600, help="problem seed base (held-out range, used by no set)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    import elmp
    from elmp.geometry.cloud import PointCloud
    from elmp.problems.sampling import sample_problems
    from elmp.types import Scene
    from elmp.verification.verify import verify

    problems = []
    for k, env in enumerate(a.envs):
        problems += sample_problems(env, a.n_per_env, seed=a.seed + k)
    rng = np.random.default_rng(0)
    clouds = [dataclasses.replace(p, scene=Scene((), {}, PointCloud(p.scene.sample_surface(a.points, rng))))
              for p in problems]  # fmt: skip
    t0 = time.perf_counter()
    out = elmp.plan_many(clouds, a.planner, checkpoint=a.checkpoint)
    wall = time.perf_counter() - t0
    rows = []
    for prim, tr in zip(problems, out):
        judged, rec = verify(prim, tr)
        rows.append({"problem_id": prim.id, "env": prim.env, "cloud_status": tr.extras["status"],
                     "primitive_status": judged.extras["status"], "stage": tr.extras.get("stage"),
                     "planning_time_s": tr.planning_time_s})  # fmt: skip
    n = len(rows)
    ok = sum(r["primitive_status"] == "ok" for r in rows)
    claimed = sum(r["cloud_status"] == "ok" for r in rows)
    false_ok = sum(r["cloud_status"] == "ok" and r["primitive_status"] != "ok" for r in rows)
    times = sorted(r["planning_time_s"] for r in rows if r["planning_time_s"] is not None)
    doc = {"n": n, "points": a.points, "planner": a.planner, "success_by_primitives": ok / n,
           "success_by_cloud": claimed / n, "cloud_ok_but_primitives_not": false_ok,
           "median_planning_time_s": float(np.median(times)) if times else None, "wall_s": wall,
           "by_env": {e: sum(r["primitive_status"] == "ok" for r in rows if r["env"] == e) /
                      max(1, sum(r["env"] == e for r in rows)) for e in a.envs},
           "rows": rows}  # fmt: skip
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=1)
    print(f"{a.planner} from {a.points}-point clouds: {ok}/{n} collision-free and reached by the primitives "
          f"({100 * ok / n:.1f} %), {claimed}/{n} verified on the cloud, {false_ok} cloud-verified paths that the "
          f"primitives reject; median {doc['median_planning_time_s']:.2f} s per problem; "
          f"{wall:.0f} s wall")  # fmt: skip


if __name__ == "__main__":
    main()
