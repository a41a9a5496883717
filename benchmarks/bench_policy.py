"""Policy cost per preset: batch-1 step latency beside a dense matmul of the same FLOP count,
training samples/s (fp32 vs bf16 autocast), and what precomputed FPS prefixes save.

Everything is measured in this run on this machine; ratios, not absolute numbers, are the
point (our machines are noisy). Run:

    python benchmarks/bench_policy.py [--presets cpu paper] [--repeats 20] [--threads 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def timeit(fn, repeats: int, warmup: int = 2) -> float:
    """Median seconds per call."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def matmul_of(flops: float):
    n = max(8, round((flops / 2) ** (1 / 3)))
    a, b = torch.randn(n, n), torch.randn(n, n)
    return (lambda: a @ b), 2 * n**3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--train-batches", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from elmp.policy.networks import PolicyNet, ball_query_cost, count_parameters, flops_per_step
    from elmp.policy.observation import ObservationBuilder, stack_statics
    from elmp.policy.pointnet2 import farthest_point_sample
    from elmp.presets import get_preset
    from elmp.problems.sampling import sample_problems
    from elmp.robot.model import RobotModel
    from elmp.training.losses import bc_loss

    model = RobotModel(dtype=torch.float32)
    problems = sample_problems("cubby", 4, seed=9500)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    for name in args.presets:
        p = get_preset(name)
        builder = ObservationBuilder(model, p.observation)
        net = PolicyNet(p.network("elmp"), builder.segments)
        f = flops_per_step(net.cfg)
        rng = np.random.default_rng(0)
        t_static = timeit(lambda: builder.statics(problems[0], rng), 5, warmup=1)
        st1 = stack_statics([builder.statics(problems[0], rng)])
        q1 = torch.as_tensor(np.asarray(problems[0].start)[None], dtype=torch.float32)

        def observe(q=q1, st=st1):
            return builder.build(q, model.frames(q), st)

        obs1 = observe()
        with torch.no_grad():
            t_obs = timeit(observe, args.repeats)
            t_fwd = timeit(lambda: net(obs1), args.repeats)
            t_step = timeit(lambda: net(observe()), args.repeats)
        mm, mm_flops = matmul_of(f["total"])
        t_mm = timeit(mm, args.repeats)
        # the alternative to fixed prefixes: FPS over the whole cloud every step for both levels
        xyz = obs1["points"][..., :3]
        t_fps = timeit(lambda: farthest_point_sample(xyz, net.cfg.sa1.n_centres), args.repeats)
        bq = ball_query_cost(net.cfg, p.observation.total) / 1e6
        print(
            f"\n[{name}] {count_parameters(net) / 1e6:.2f} M parameters, {f['total'] / 1e6:.1f} MFLOP per step "
            f"(sa1 {f['sa1'] / 1e6:.1f}, sa2 {f['sa2'] / 1e6:.1f}, sa3 {f['sa3'] / 1e6:.1f}, "
            f"decoder {f['decoder'] / 1e6:.1f}; ball queries ~{bq:.1f})"
        )
        print(
            f"  batch-1 step {1e3 * t_step:.2f} ms = observation {1e3 * t_obs:.2f} + forward {1e3 * t_fwd:.2f}; "
            f"dense matmul of the same FLOPs ({mm_flops / 1e6:.0f} MFLOP): {1e3 * t_mm:.2f} ms "
            f"-> step/matmul {t_step / t_mm:.1f}x ({mm_flops / t_mm / 1e9:.0f} GFLOP/s peak here)"
        )
        print(
            f"  per-problem constants (once per problem): {1e3 * t_static:.1f} ms; "
            f"FPS of the whole cloud for SA1 centres, avoided per step: {1e3 * t_fps:.2f} ms "
            f"({t_fps / t_step:.2f}x a whole step)"
        )

        # training throughput: the train_bc step (observation, forward, BC loss, backward, Adam)
        bs = p.bc_batch_size
        st = stack_statics([builder.statics(problems[i % 4], rng) for i in range(bs)])
        q = torch.as_tensor(np.stack([problems[i % 4].start for i in range(bs)]), dtype=torch.float32)
        q_next = q + 0.01
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        for amp in ("none", "bf16"):
            ctx = torch.autocast("cpu", dtype=torch.bfloat16) if amp == "bf16" else torch.autocast("cpu", enabled=False)

            def train_step():
                with ctx:
                    delta = net(builder.build(q, model.frames(q), st))
                loss = bc_loss(model, q, delta.float(), q_next, st["tool_spheres"])["loss"]
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
                opt.step()

            t = timeit(train_step, args.train_batches, warmup=1)
            fwd_bwd = 3 * f["total"] * bs
            print(
                f"  training, batch {bs}, {amp}: {bs / t:.0f} samples/s ({t:.2f} s/step, "
                f"{fwd_bwd / t / 1e9:.1f} GFLOP/s of dense work)"
            )


if __name__ == "__main__":
    main()
