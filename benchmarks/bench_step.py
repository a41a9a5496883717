"""The network step of trained checkpoints: the tensor step against the numpy step, batch 1 and 20.

For each checkpoint (e.g. the shipped model and a candidate with the look-ahead), in this run on
this machine: the median time of one policy step (``Policy.step`` under ``inference_mode``, the
tensor step, and :class:`elmp.policy.fast.NumpyStep`, the rollout's) at batch 1 and at batch 20
on held-out-like problems, and the ratios — numpy / tensor per checkpoint, and each checkpoint's
numpy step against the first one's. A rollout's planning time is steps × this plus FK and the stop
test, so the ratios say what a look-ahead (a second FK and nearest-point search per look) costs.

    python benchmarks/bench_step.py --checkpoints src/elmp/checkpoints/elmp-cpu.pt CANDIDATE.pt [--threads 1]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from bench_policy import timeit as median_time  # (the median seconds per call; run as a script from benchmarks/)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoints", nargs="+", required=True)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    from elmp.runtime import set_threads

    set_threads(args.threads)  # (torch's, numba's and numpy's BLAS: a BLAS pool beside another job stalls)

    from elmp.policy.checkpoint import load_policy
    from elmp.policy.fast import NumpyStep, supports
    from elmp.policy.observation import stack_statics
    from elmp.problems.sampling import sample_problems

    problems = [p for env in ("tabletop", "cubby", "dresser") for p in sample_problems(env, 7, seed=args.seed)][:20]
    rows = {}
    for path in args.checkpoints:
        policy = load_policy(path)
        opts = getattr(policy.net, "opts", None)  # (another kind: no options, no look-ahead)
        look = int(opts.lookahead_steps) if getattr(opts, "lookahead", False) else 0
        st = stack_statics([policy.builder.statics(p, np.random.default_rng(i)) for i, p in enumerate(problems)])
        q = torch.as_tensor(np.stack([p.start for p in problems]), dtype=torch.float32)
        out = {"look": look}
        for B in (1, 20):
            sub = {k: v[:B] for k, v in st.items()}
            with torch.inference_mode():
                ctx = policy.context(sub)
                frames = policy.model.frames(q[:B])
                out[f"tensor{B}"] = median_time(lambda: policy.step(q[:B], frames, ctx), args.repeats)
                if supports(policy.net):
                    fast = NumpyStep(policy, ctx)
                    qn, fn = q[:B].numpy(), frames.numpy()
                    out[f"numpy{B}"] = median_time(lambda: fast(qn, fn), args.repeats)
        rows[path] = out
    first = rows[args.checkpoints[0]]
    print(f"threads {args.threads}, {args.repeats} repeats, medians in ms (first checkpoint: the baseline)")
    print(f"{'checkpoint':48s} {'looks':>5s} {'tensor1':>8s} {'numpy1':>8s} {'n/t':>5s} {'tensor20':>9s} "
          f"{'numpy20':>8s} {'n/t':>5s} {'numpy1 /1st':>11s} {'numpy20 /1st':>12s}")  # fmt: skip
    for path, r in rows.items():
        n1, n20 = r.get("numpy1", float("nan")), r.get("numpy20", float("nan"))
        print(f"{path[-48:]:48s} {r['look']:5d} {1e3 * r['tensor1']:8.2f} {1e3 * n1:8.2f} {n1 / r['tensor1']:5.2f} "
              f"{1e3 * r['tensor20']:9.2f} {1e3 * n20:8.2f} {n20 / r['tensor20']:5.2f} "
              f"{n1 / first.get('numpy1', np.nan):11.2f} {n20 / first.get('numpy20', np.nan):12.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
