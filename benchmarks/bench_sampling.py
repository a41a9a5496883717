"""Problem sampling cost per family: ms/problem (mean, median, p90) with a random tool and bare.

The paper reports 82 ms per problem. The baseline measured in the same run is the cost of the
scene alone (drawing the family's obstacles), so the ratio says how much the feasibility work
(IK, sphere and mesh checks, tool generation) adds on this machine. Run:

    python benchmarks/bench_sampling.py [--n 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=30)
    args = ap.parse_args()
    from elmp.problems.sampling import ProblemSampler, sample_problems
    from elmp.scenes import ENVIRONMENTS, sample_environment
    from elmp.tools import sample_tool

    sampler = ProblemSampler()
    sample_problems("tabletop", 2, seed=12345, sampler=sampler)  # warm-up
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(100):
        _ = sample_tool(rng).spheres
    tool_ms = (time.perf_counter() - t0) * 10
    print(f"tool generation alone: {tool_ms:.1f} ms/tool")
    print(f"{'env':10s} {'tool':7s} {'mean ms':>8s} {'median':>7s} {'p90':>7s} {'scene ms':>9s} {'x scene':>8s}")
    for env in ENVIRONMENTS:
        t0 = time.perf_counter()
        for _ in range(100):
            sample_environment(env, rng)
        scene_ms = (time.perf_counter() - t0) * 10
        for tool in ("random", "none"):
            ts = []
            for i in range(args.n):
                t = time.perf_counter()
                sample_problems(env, 1, seed=1000 + i, tool=tool, sampler=sampler)
                ts.append(1000 * (time.perf_counter() - t))
            ts = np.array(ts)
            print(
                f"{env:10s} {tool:7s} {ts.mean():8.1f} {np.median(ts):7.1f} {np.percentile(ts, 90):7.1f} "
                f"{scene_ms:9.2f} {ts.mean() / scene_ms:8.1f}"
            )


if __name__ == "__main__":
    main()
