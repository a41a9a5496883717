"""The classical planners' warm worker pool: RRTConnect on one problem at a time, as the hybrid's
fallback, ``elmp.plan`` and ``elmp serve`` call it, with the pool kept between calls (now) against
a fresh worker per call (as before: the pool closed after every call), in the same run.

    python benchmarks/bench_warm_pool.py --n 6
"""

from __future__ import annotations

import argparse
import statistics
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=6, help="problems, each planned alone, for each mode")
    ap.add_argument("--seed", type=int, default=31)
    a = ap.parse_args()

    from elmp.planning import classical, workers
    from elmp.problems.sampling import sample_problems

    problems = sample_problems("tabletop", a.n, seed=a.seed)
    planner = classical.OMPLPlanner("rrtconnect", workers=1)
    planner.plan_many(problems[:1], seed=0)  # (imports, numba caches of this process)
    times = {"fresh worker per call": [], "warm pool": []}
    for k, p in enumerate(problems):
        for mode in times:  # interleaved: the machine's load hits both alike
            if mode.startswith("fresh"):
                workers._close_kept()
            t0 = time.perf_counter()
            planner.plan_many([p], seed=k)
            times[mode].append(time.perf_counter() - t0)
    fresh, warm = (statistics.median(v) for v in times.values())
    for mode, v in times.items():
        print(f"{mode:24s} median {statistics.median(v) * 1000:8.1f} ms  (n={len(v)})")
    print(f"warm / fresh: {warm / fresh:.3f}")


if __name__ == "__main__":
    main()
