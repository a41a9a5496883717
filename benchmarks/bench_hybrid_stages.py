"""Where the hybrid's time goes, against RRTConnect in the same run (issue: plans in milliseconds).

Plans the first ``--n`` problems of a problem file one at a time (as ``elmp.plan`` and ``elmp
serve`` do), each in this process, with the hybrid and with RRTConnect, interleaved so that the
machine's load falls on both alike. Prints, per planner, the median and 95th percentile of the
wall time per problem (verification and timing included, as a user sees it) and, for the hybrid,
the median of each stage's time (``stage_time_s``: checks, policy, refine, fallback) and how often
each stage produced the path; then the ratio hybrid / RRTConnect. With ``--compile``, the hybrid
with its policy step compiled (``compile=True``) is a third planner of the same interleaved run,
and the ratio compiled / eager is printed too; `--rollouts 4 2` adds the hybrid with fewer policy
rollouts per problem (the curve of time against success). Timings are printed, never asserted.

    python benchmarks/bench_hybrid_stages.py --problems runs/sets/heldout.json --n 30 [--compile]
"""

from __future__ import annotations

import argparse
import collections
import statistics
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", required=True)
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--checkpoint")
    ap.add_argument("--compile", action="store_true", help="also the hybrid with its policy step compiled")
    ap.add_argument("--rollouts", type=int, nargs="+", default=[],
                    help="also the hybrid (compiled with --compile) with these numbers of policy rollouts per problem "
                    "(default 8): the speed / success curve")  # fmt: skip
    a = ap.parse_args()

    import elmp
    from elmp.problems.io import load_problems

    problems = list(load_problems(a.problems))[: a.n]
    runs = {"hybrid": ("hybrid", {"checkpoint": a.checkpoint}), "rrtconnect": ("rrtconnect", {})}
    if a.compile:
        runs["hybrid-compiled"] = ("hybrid", {"checkpoint": a.checkpoint, "compile": True})
    from elmp.planning.hybrid import HybridConfig

    for r in a.rollouts:
        opts = {"checkpoint": a.checkpoint, "cfg": HybridConfig(n_rollouts=r)}
        runs[f"hybrid-r{r}" + ("-compiled" if a.compile else "")] = ("hybrid", dict(opts, compile=True) if a.compile
                                                                      else opts)  # fmt: skip
    import elmp.api

    elmp.api.MAX_KEPT_PLANNERS = max(elmp.api.MAX_KEPT_PLANNERS, len(runs))  # every planner kept warm
    for name, (planner, opts) in runs.items():  # warm: model, checkers, workers, compiled kernels
        t0 = time.perf_counter()
        for p in problems[:2]:
            elmp.plan(p, planner=planner, **opts)
        print(f"{name}: warm-up on 2 problems {time.perf_counter() - t0:.1f} s")
    wall = {name: [] for name in runs}
    ok = collections.Counter()
    stages = collections.defaultdict(list)
    produced = collections.Counter()
    for k, p in enumerate(problems):
        for name, (planner, opts) in runs.items():
            t0 = time.perf_counter()
            tr = elmp.plan(p, planner=planner, seed=k, **opts)
            wall[name].append(time.perf_counter() - t0)
            ok[name] += tr.success
            if name == "hybrid":
                for s, v in (tr.result.stage_time_s or {}).items():
                    stages[s].append(v)
                produced[tr.stage or "none"] += 1
    n = len(problems)
    for name, v in wall.items():
        print(f"{name:11s} success {ok[name]}/{n}  median {1000 * statistics.median(v):8.1f} ms  "
              f"p95 {1000 * float(np.percentile(v, 95)):8.1f} ms")  # fmt: skip
    shares = ", ".join(f"{s} {1000 * statistics.median(v):.1f}" for s, v in stages.items())
    print(f"hybrid stages (median ms): {shares}")
    print("path produced by: " + ", ".join(f"{s} {c}" for s, c in produced.most_common()))
    med = {name: statistics.median(v) for name, v in wall.items()}
    print(f"hybrid / rrtconnect (median wall): {med['hybrid'] / med['rrtconnect']:.2f}")
    if a.compile:
        print(
            f"hybrid-compiled / hybrid (median wall): {med['hybrid-compiled'] / med['hybrid']:.2f}; "
            f"hybrid-compiled / rrtconnect: {med['hybrid-compiled'] / med['rrtconnect']:.2f}"
        )


if __name__ == "__main__":
    main()
