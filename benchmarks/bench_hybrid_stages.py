"""Where the hybrid's time goes, against RRTConnect in the same run (issue: plans in milliseconds).

Plans the first ``--n`` problems of a problem file one at a time (as ``elmp.plan`` and ``elmp
serve`` do) with a hybrid variant and with RRTConnect, interleaved problem by problem so that the
machine's load falls on both alike. Prints, per variant, the median and 95th percentile of the
wall time per problem (verification and timing included, as a user sees it), success, and for the
hybrid the median of each stage's time (``stage_time_s``: checks, policy, refine, fallback; the
timing of a verified path runs on the timing worker while it is verified, inside its stage) and how
often each stage produced the path; then the ratio hybrid / RRTConnect of that variant's run.

Each variant runs in **a process of its own** (beside its own RRTConnect): a ``torch.compile``d
policy in a process slows every other planner of that process (measured: the eager hybrid 164 →
263 ms, RRTConnect 149 → 209 ms with a compiled hybrid planning in between), so variants that
share a process do not measure what a user of one of them sees. Ratios between variants come from
runs one after the other (printed as such). Variants: ``eager`` (the default hybrid: on the CPU
its network step and projection run in numpy, :mod:`elmp.policy.fast`), with ``--compile`` also
``compiled`` (``compile=True``: the tensor step as ``torch.compile`` kernels), with
``--rollouts 4 2`` the hybrid with that many policy rollouts per problem (compiled with
``--compile``). Timings are printed, never asserted.

    python benchmarks/bench_hybrid_stages.py --problems runs/sets/heldout.json --n 40 [--compile]
"""

from __future__ import annotations

import argparse
import collections
import json
import statistics
import subprocess
import sys
import time

import numpy as np


def child(a) -> dict:
    """Plan the problems with one hybrid variant and RRTConnect in this process -> times and counts."""
    import elmp
    import elmp.api
    from elmp.planning.hybrid import HybridConfig
    from elmp.problems.io import load_problems

    problems = list(load_problems(a.problems))[: a.n]
    opts = {"checkpoint": a.checkpoint}
    if a.variant_compile:
        opts["compile"] = True
    if a.variant_rollouts:
        opts["cfg"] = HybridConfig(n_rollouts=a.variant_rollouts)
    runs = {"hybrid": ("hybrid", opts), "rrtconnect": ("rrtconnect", {})}
    elmp.api.MAX_KEPT_PLANNERS = max(elmp.api.MAX_KEPT_PLANNERS, len(runs))  # both kept warm
    warm = {}
    for name, (planner, o) in runs.items():  # warm: model, checkers, workers, compiled kernels
        t0 = time.perf_counter()
        for p in problems[:2]:
            elmp.plan(p, planner=planner, **o)
        warm[name] = time.perf_counter() - t0
    wall = {name: [] for name in runs}
    ok = collections.Counter()
    stages = collections.defaultdict(list)
    produced = collections.Counter()
    for k, p in enumerate(problems):
        for name, (planner, o) in runs.items():
            t0 = time.perf_counter()
            tr = elmp.plan(p, planner=planner, seed=k, **o)
            wall[name].append(time.perf_counter() - t0)
            ok[name] += tr.success
            if name == "hybrid":
                for s, v in (tr.result.stage_time_s or {}).items():
                    stages[s].append(v)
                produced[tr.stage or "none"] += 1
    n = len(problems)
    return {"wall": wall, "ok": dict(ok), "stages": stages, "produced": dict(produced), "warm": warm, "n": n}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", required=True)
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--checkpoint")
    ap.add_argument("--compile", action="store_true", help="also the hybrid with its policy step compiled")
    ap.add_argument("--rollouts", type=int, nargs="+", default=[],
                    help="also the hybrid (compiled with --compile) with these numbers of policy rollouts per problem "
                    "(default 8): the speed / success curve")  # fmt: skip
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--variant-compile", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--variant-rollouts", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(a)))
        return

    variants = {"eager": []}
    if a.compile:
        variants["compiled"] = ["--variant-compile"]
    for r in a.rollouts:
        variants[f"r{r}" + ("-compiled" if a.compile else "")] = ["--variant-rollouts", str(r)] + (
            ["--variant-compile"] if a.compile else []
        )
    base = [sys.executable, __file__, "--child", "--problems", a.problems, "--n", str(a.n)]
    if a.checkpoint:
        base += ["--checkpoint", a.checkpoint]
    med = {}
    for name, extra in variants.items():
        out = subprocess.run(base + extra, check=True, capture_output=True, text=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        n = r["n"]
        print(f"== {name} (its own process; warm-up on 2 problems: "
              + ", ".join(f"{k} {v:.1f} s" for k, v in r["warm"].items()) + ")")  # fmt: skip
        for planner, v in r["wall"].items():
            mid, p95 = 1000 * statistics.median(v), 1000 * float(np.percentile(v, 95))
            print(f"  {planner:11s} success {r['ok'].get(planner, 0)}/{n}  median {mid:8.1f} ms  p95 {p95:8.1f} ms")
        shares = ", ".join(f"{s} {1000 * statistics.median(v):.1f}" for s, v in r["stages"].items())
        print(f"  hybrid stages (median ms): {shares}")
        by = collections.Counter(r["produced"]).most_common()
        print("  path produced by: " + ", ".join(f"{s} {c}" for s, c in by))
        m = {k: statistics.median(v) for k, v in r["wall"].items()}
        med[name] = m["hybrid"]
        print(f"  hybrid / rrtconnect (median wall, same process): {m['hybrid'] / m['rrtconnect']:.2f}")
    for name, v in med.items():
        if name != "eager":
            print(f"{name} / eager (median wall, runs one after the other): {v / med['eager']:.2f}")


if __name__ == "__main__":
    main()
