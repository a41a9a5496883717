"""Closed-loop deployment (SPEC §7): a checkpoint driven by simulated depth cameras at 10 Hz, the policy
at 30 Hz, the safety filter, and the mesh checker as ground truth — on N problems, static scenes vs the
same scenes with a sphere sweeping across the route.

Prints success, collision (env / self), safety-filter hold rate and reasons, and the per-step latency
(mean / p95) of each stage — render, self filter, resample, perception (per 10 Hz frame), observation,
policy, safety, step (per 30 Hz step) — beside the baseline measured in the same run: a bare policy
step (observation + forward on the problem's sampled statics, no perception, no safety). Ratios, not
absolute numbers, are the point (our machines are noisy and shared). Run:

    python benchmarks/bench_deploy.py --checkpoint runs/bc-elmp-cpu.best.pt
        [--n 6] [--max-steps 90] [--env mixed] [--problems P.json] [--threads 1] [--json out.json]

The checkpoint is copied first (a training run may be rewriting it).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="policy checkpoint (.pt)")
    ap.add_argument("--problems", help="a problem file; default: --n sampled held-out problems of --env")
    ap.add_argument("--env", default="mixed", help="scene family to sample (tabletop, cubby, dresser, ... or mixed)")
    ap.add_argument("--n", type=int, default=6, help="problems (default 6)")
    ap.add_argument("--seed", type=int, default=9000, help="problem seed (default 9000: held-out)")
    ap.add_argument("--max-steps", type=int, default=90, help="policy steps per run (default 90 = 3 s)")
    ap.add_argument("--speed", type=float, default=0.2, help="moving sphere speed (m/s)")
    ap.add_argument("--noise", type=float, default=0.002, help="depth noise std (m)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", help="write both summaries here")
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    torch.set_num_threads(args.threads)
    # the CPU ball query of PointNet++ is a numba prange kernel: its OpenMP workers spin after each
    # call and, on a small shared machine, slow every torch op after it ~20x (a bare policy step:
    # 320 ms with numba's default 2 threads vs 11 ms with 1, measured on our 2-core machine)
    import numba

    numba.set_num_threads(max(1, min(args.threads, numba.config.NUMBA_NUM_THREADS)))
    from elmp.deploy.camera import default_cameras
    from elmp.deploy.loop import bare_policy_latency, deploy_problems, deployment_summary, load_policy, summary_text
    from elmp.policy.checkpoint import load_checkpoint

    tmp = tempfile.mkdtemp(prefix="bench-deploy-")
    try:
        path = os.path.join(tmp, "policy.pt")
        shutil.copyfile(args.checkpoint, path)
        ck = load_checkpoint(path)
        policy = load_policy(ck)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.problems:
        from elmp.problems.io import load_problems

        problems = load_problems(args.problems).problems[: args.n]
    else:
        from elmp.problems.sampling import sample_problems

        t0 = time.perf_counter()
        problems = sample_problems(args.env, args.n, seed=args.seed)
        print(f"sampled {len(problems)} {args.env} problems (seed {args.seed}) in {time.perf_counter() - t0:.1f} s")
    cams = default_cameras(noise_std=args.noise, dropout=0.01, edge_flying=0.2, edge_invalid=0.2)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    threads = f"torch {torch.__version__} with {torch.get_num_threads()} thread(s), numba {numba.get_num_threads()}"
    print(f"machine: {platform.machine()} {os.cpu_count()} CPUs, {threads}; load average {load}")
    print(f"checkpoint: {args.checkpoint} (stage {ck.get('stage')}, step {ck.get('step')}, preset {ck.get('preset')}, "
          f"observation {ck['observation']})")  # fmt: skip
    print(f"cameras: {len(cams)} x {cams[0].width}x{cams[0].height}, noise {args.noise} m, policy 30 Hz, perception "
          f"10 Hz, {args.max_steps} steps max; moving: a 5 cm sphere at {args.speed} m/s across the route")  # fmt: skip

    base = np.concatenate([bare_policy_latency(policy, p, n=20) for p in problems])
    docs, wall = {}, {}
    for moving in (False, True):
        name = "moving" if moving else "static"
        t0 = time.perf_counter()
        res = deploy_problems(policy, problems, moving=moving, camera_cfg=cams, max_steps=args.max_steps,
                              speed=args.speed)  # fmt: skip
        wall[name] = time.perf_counter() - t0
        docs[name] = deployment_summary(res, base)
        docs[name]["wall_s"] = wall[name]
        docs[name]["runs"] = [
            {k: r.to_dict()[k] for k in ("problem_id", "success", "reached", "env_collision", "self_collision",
                                         "n_steps", "n_holds", "hold_reasons", "position_error")}
            for r in res
        ]  # fmt: skip
    # the baseline again after the runs: the machine may have changed under us
    base2 = np.concatenate([bare_policy_latency(policy, p, n=20) for p in problems])
    print()
    print(summary_text(docs))
    print(f"bare step re-measured after the runs: {1e3 * base2.mean():.2f} ms mean ({1e3 * base.mean():.2f} before); "
          f"wall {wall['static']:.0f} s static, {wall['moving']:.0f} s moving")  # fmt: skip
    step = docs["static"]["latency"]["step"]["mean_ms"]
    per = docs["static"]["latency"]["perception"]["mean_ms"]
    print(f"control-loop budget at 30 Hz: 33.3 ms; measured step {step:.1f} ms + perception {per:.1f} ms / 3 steps "
          f"= {step + per / 3:.1f} ms per step on average")  # fmt: skip
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"checkpoint": args.checkpoint, "cpus": os.cpu_count(), "threads": torch.get_num_threads(),
                       "conditions": docs}, f, indent=2)  # fmt: skip
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
