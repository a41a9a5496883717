"""Expert planners on the same problems: success, seconds per trajectory, path length.

Samples ``--n`` problems in each of tabletop, cubby and dresser (random tools, seed 9000, a seed
range training never uses), then runs every planner configuration through the real
``elmp generate-data`` machinery (worker processes, post-processing, re-checks). Prints per
configuration and environment: success rate, mean planning+post-processing seconds per problem
(measured in the worker), trajectories per hour of wall time with ``--workers`` workers, the
mean joint-space path length of successful trajectories, and the path-length ratio to the
reference (AIT* with the long budget) on the problems both solved. Run:

    python benchmarks/bench_experts.py --n 100 --workers 2 --long 5
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100, help="problems per environment")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--long", type=float, default=5.0, help="the long AIT* budget (s)")
    ap.add_argument("--json", help="also write the table here")
    args = ap.parse_args()

    from elmp.data.generate import GenerateConfig, generate, read_rows
    from elmp.planning.ompl import PlannerConfig
    from elmp.problems.sampling import ProblemSampler, sample_problems

    sampler = ProblemSampler()
    problems = []
    for env in ("tabletop", "cubby", "dresser"):
        problems += sample_problems(env, args.n, seed=9000, sampler=sampler)
    env_of = {p.id: p.env for p in problems}
    configs = [
        ("rrtconnect best-of-2 (default)", PlannerConfig("rrtconnect", time_limit=2.0)),
        ("rrtconnect single run", PlannerConfig("rrtconnect", time_limit=2.0, restarts=1)),
        ("rrtconnect best-of-3", PlannerConfig("rrtconnect", time_limit=2.0, restarts=3)),
        ("bitstar 1s", PlannerConfig("bitstar", time_limit=1.0)),
        ("aitstar 1s", PlannerConfig("aitstar", time_limit=1.0)),
        (f"aitstar {args.long:g}s (reference)", PlannerConfig("aitstar", time_limit=args.long)),
    ]
    results = {}
    tmp = tempfile.mkdtemp(prefix="elmp-bench-")
    for name, pc in configs:
        out = os.path.join(tmp, name.split()[0] + f"-{pc.time_limit:g}.h5")
        t0 = time.perf_counter()
        generate(problems, out, GenerateConfig(planner=pc, workers=args.workers, shard_size=1000), progress=False)
        wall = time.perf_counter() - t0
        rows, rejected, _ = read_rows(out)
        results[name] = {"rows": {r["problem_id"]: r for r in rows}, "rejected": rejected, "wall": wall}
    ref = results[configs[-1][0]]["rows"]
    table = []
    print(f"{len(problems)} problems ({args.n} per env), {args.workers} workers")
    print(
        f"{'planner':28s} {'env':9s} {'success':>8s} {'s/problem':>10s} {'traj/h':>8s} {'length':>8s} "
        f"{'len/ref':>8s} {'rejects'}"
    )
    for name, _ in configs:
        res = results[name]
        for env in ("all", "tabletop", "cubby", "dresser"):
            ids = [p.id for p in problems if env == "all" or p.env == env]
            rows = [res["rows"][i] for i in ids if i in res["rows"]]
            rej = [r for r in res["rejected"] if env == "all" or env_of.get(r["problem_id"]) == env]
            n = len(ids)
            secs = np.mean([r["total_time_s"] for r in rows]) if rows else float("nan")
            common = [i for i in ids if i in res["rows"] and i in ref]
            ratio = (
                np.mean([res["rows"][i]["length"] for i in common]) / np.mean([ref[i]["length"] for i in common])
                if common
                else float("nan")
            )
            reasons = {}
            for r in rej:
                reasons[r["reason"]] = reasons.get(r["reason"], 0) + 1
            per_hour = 3600 * len(rows) / res["wall"] * (n / len(problems)) if env == "all" else float("nan")
            line = {
                "planner": name,
                "env": env,
                "success": len(rows) / n,
                "s_per_problem": float(secs),
                "traj_per_hour": per_hour,
                "length": float(np.mean([r["length"] for r in rows])) if rows else None,
                "length_ratio_to_ref": float(ratio),
                "rejects": reasons,
            }
            table.append(line)
            print(
                f"{name:28s} {env:9s} {line['success']:8.1%} {secs:10.3f} "
                f"{per_hour:8.0f} {line['length'] or float('nan'):8.3f} {ratio:8.3f} {reasons}"
            )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(table, f, indent=1)


if __name__ == "__main__":
    main()
