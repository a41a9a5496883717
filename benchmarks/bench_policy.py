"""Policy cost: the ``local`` kind against the PointNet++ ``elmp`` kind, then per-preset details.

Part 1 (always): both kinds at the ``cpu`` preset with goal conditioning, in this run —
BC training samples/s (the ``train_bc`` step: observation / context, forward, BC loss, backward,
Adam; ``elmp`` on batches of 64 random waypoints, ``local`` on batches of 8 whole 50-waypoint
trajectories), APG seconds per iteration (the ``apg_rollout`` of ``train_apg``: batch 16,
horizon 69, backward), the batch-1 policy step (FK + step) and the cold start (query → first
action: observation constants, encoding, first step), each as a ratio local / elmp; for the
``local`` kind also the step followed by the clearance projection (``elmp.policy.clearance``):
when no sphere is within the margin (one check) and when every iteration runs.

Part 2 (``--detail``): per preset, the batch-1 step beside a dense matmul of the same FLOP count,
training samples/s (fp32 vs bf16 autocast), and what precomputed FPS prefixes save.

Everything is measured in this run on this machine; ratios, not absolute numbers, are the
point (our machines are noisy). Run:

    python benchmarks/bench_policy.py [--threads 1] [--apg-iterations 2] [--detail --presets cpu paper]
"""

from __future__ import annotations

import argparse
import itertools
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


def compare(args) -> None:
    """Part 1: local vs elmp (see the module docstring)."""
    import dataclasses

    from elmp.geometry.sdf import pack_scenes
    from elmp.policy.networks import Policy, build_network
    from elmp.policy.observation import ObservationBuilder, stack_statics
    from elmp.policy.presets import get_preset
    from elmp.policy.rollout import target_matrices
    from elmp.problems.sampling import sample_problems
    from elmp.robot.model import robot_model
    from elmp.training.apg import APGLossWeights, apg_rollout
    from elmp.training.bc import trajectory_steps
    from elmp.training.losses import bc_loss

    model = robot_model()
    p = get_preset("cpu")
    problems = sample_problems("cubby", 8, seed=9500) + sample_problems("tabletop", 8, seed=9501)
    rows = {}
    for kind in ("elmp", "local"):
        torch.manual_seed(0)
        cfg = dataclasses.replace(p.network(kind), goal_q=True)
        builder = ObservationBuilder(model, p.observation, goal_q=True)
        net = build_network(cfg, builder)
        policy = Policy(net, builder)
        rng = np.random.default_rng(0)
        statics = [builder.statics(q, rng) for q in problems]
        st = stack_statics(statics)
        starts = torch.as_tensor(np.stack([q.start for q in problems]), dtype=torch.float32)
        goals = st["goal_q"].float()
        s_ = torch.linspace(0, 1, 50)[None, :, None]
        traj = (1 - s_) * starts[:, None] + s_ * goals[:, None]  # (16, 50, 7) straight-line "experts"
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)

        if kind == "local":
            n_traj = p.bc_traj_batch_size

            counter = itertools.count()

            def bc_step():
                i = next(counter)
                idx = torch.arange(n_traj) + (i % 2) * n_traj
                r, t = trajectory_steps(n_traj, 49, 49, 0, i)
                k = idx[r]
                q, qn = traj[k, t], traj[k, t + 1]
                ctx = policy.context({n: v[idx] for n, v in st.items()})
                delta = policy.step(q, model.frames(q), ctx, r)
                return q, delta, qn, st["tool_spheres"][k]

            samples = n_traj * 49
        else:
            bs = p.bc_batch_size
            g = torch.Generator().manual_seed(0)

            def bc_step():
                k, t = torch.randint(0, 16, (bs,), generator=g), torch.randint(0, 49, (bs,), generator=g)
                q, qn = traj[k, t], traj[k, t + 1]
                sub = {n: v[k] for n, v in st.items()}
                delta = policy.step(q, model.frames(q), sub)
                return q, delta, qn, sub["tool_spheres"]

            samples = bs

        def train_step():
            q, delta, qn, ts = bc_step()
            loss = bc_loss(model, q, delta, qn, ts)["loss"]
            opt.zero_grad()
            loss.backward()
            opt.step()

        t_bc = timeit(train_step, args.train_batches, warmup=1)
        scenes = pack_scenes([q.scene for q in problems])
        T_target = target_matrices(problems)
        w = APGLossWeights()

        def apg_iteration():
            r = apg_rollout(net, builder, starts, st, scenes, T_target, 69, w)
            opt.zero_grad()
            r.loss.backward()
            opt.step()

        t_apg = timeit(apg_iteration, args.apg_iterations, warmup=0)
        st1 = stack_statics([statics[0]])
        q1 = starts[:1]
        with torch.no_grad():
            ctx1 = policy.context(st1)
            t_step = timeit(lambda: policy.step(q1, model.frames(q1), ctx1), args.repeats)

            def cold():  # query -> first action: constants (scene and target points, goal IK), encoding, step
                s1 = stack_statics([builder.statics(problems[0], np.random.default_rng(1))])
                return policy.step(q1, model.frames(q1), policy.context(s1))

            t_cold = timeit(cold, args.repeats)
            t_statics = timeit(lambda: builder.statics(problems[0], np.random.default_rng(1)), args.repeats)
            t_ctx = timeit(lambda: policy.context(st1), args.repeats)
            clear = {}
            t_np = None
            if kind == "local":  # the rollout's numpy step (elmp.policy.fast), the same arithmetic
                from elmp.policy.fast import NumpyStep

                fast = NumpyStep(policy, ctx1)
                t_np = timeit(lambda: fast(q1.numpy(), model.frames(q1).numpy()), args.repeats)
            if kind == "local":  # the step followed by the clearance projection (elmp.policy.clearance)
                from elmp.policy.clearance import ClearanceConfig, CloudClearance, clearance_clouds

                n_cloud = ClearanceConfig().cloud_points
                dense = clearance_clouds(problems[:1], n_cloud, [1])  # the planners' cloud: sampled per problem

                def cloud_setup():  # per problem: sample the projection's cloud, build its KD-tree
                    c = clearance_clouds(problems[:1], n_cloud, [1])
                    return CloudClearance(model, c["scene"], st1["tool_spheres"], c["has_scene"],
                                          ClearanceConfig(taper=0.0))  # fmt: skip

                clear["setup"] = timeit(cloud_setup, args.repeats)
                for name, cfg in (
                    ("check", ClearanceConfig(margin=0.0, taper=0.0)),  # nothing within the margin
                    ("full", ClearanceConfig(margin=1.0, taper=0.0, step=1e-9)),
                ):  # every iteration
                    cc = CloudClearance(model, dense["scene"], st1["tool_spheres"], dense["has_scene"], cfg)
                    clear[name] = timeit(lambda cc=cc: cc.project(q1 + policy.step(q1, model.frames(q1), ctx1)),
                                         args.repeats)  # fmt: skip
                    # the projection alone: numpy (the CPU's, compiled Jacobian) and the tensor path (autograd)
                    q_in = q1 + policy.step(q1, model.frames(q1), ctx1)
                    clear[name + "_np"] = timeit(lambda cc=cc: cc.project(q_in), args.repeats)
                    clear[name + "_t"] = timeit(lambda cc=cc: cc.project(q_in, tensors=True), args.repeats)
        rows[kind] = {"bc": samples / t_bc, "apg": t_apg, "step": t_step, "cold": t_cold, "statics": t_statics,
                      "context": t_ctx, "params": sum(x.numel() for x in net.parameters()), "clear": clear,
                      "numpy_step": t_np}  # fmt: skip
    a, b = rows["elmp"], rows["local"]
    from elmp.policy.clearance import ClearanceConfig

    def ms(key):
        return f"{1e3 * a[key]:20.2f}{1e3 * b[key]:14.2f}{a[key] / b[key]:15.1f}x faster"

    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s); cpu preset, goal-conditioned")
    print(f"{'':28s}{'elmp (PointNet++)':>20s}{'local':>14s}{'local / elmp':>16s}")
    print(f"{'parameters (M)':28s}{a['params'] / 1e6:20.2f}{b['params'] / 1e6:14.2f}")
    print(f"{'BC samples/s':28s}{a['bc']:20.0f}{b['bc']:14.0f}{b['bc'] / a['bc']:15.1f}x")
    print(f"{'APG s/iteration (16 x 69)':28s}{a['apg']:20.2f}{b['apg']:14.2f}{a['apg'] / b['apg']:15.1f}x faster")
    print(f"{'batch-1 step (ms)':28s}{ms('step')}")
    print(
        f"{'  local, numpy step (ms)':28s}{'-':>20s}{1e3 * b['numpy_step']:14.2f}   "
        f"{b['step'] / b['numpy_step']:.1f}x faster than its tensor step (the rollout's, elmp.policy.fast)"
    )
    print(f"{'cold start (ms)':28s}{ms('cold')}")
    print(f"{'  of which constants (ms)':28s}{1e3 * a['statics']:20.2f}{1e3 * b['statics']:14.2f}")
    print(f"{'  of which encoding (ms)':28s}{'-':>20s}{1e3 * b['context']:14.2f}")
    c, it = b["clear"], ClearanceConfig().iterations
    print(f"{'step + clearance (ms)':28s}{'-':>20s}{1e3 * c['check']:14.2f}   nothing within the margin "
          f"({c['check'] / b['step']:.1f}x the step)")  # fmt: skip
    print(f"{'':28s}{'-':>20s}{1e3 * c['full']:14.2f}   all {it} projection iterations ({c['full'] / b['step']:.1f}x)")
    for name, what in (("check", "one check"), ("full", f"all {it} iterations")):
        print(
            f"{'  projection alone (ms)':28s}{'-':>20s}{1e3 * c[name + '_np']:14.2f}   {what}, numpy; tensors "
            f"{1e3 * c[name + '_t']:.2f} ({c[name + '_t'] / c[name + '_np']:.1f}x)"
        )
    print(f"{'  + its cloud, per problem':28s}{'-':>20s}{1e3 * c['setup']:14.2f}   {ClearanceConfig().cloud_points} "
          "points sampled + KD-tree (before the first projection)")  # fmt: skip


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--train-batches", type=int, default=5)
    ap.add_argument("--apg-iterations", type=int, default=2)
    ap.add_argument("--detail", action="store_true", help="also the per-preset details (part 2)")
    args = ap.parse_args()
    from elmp.runtime import set_threads

    set_threads(args.threads)  # torch and the ball query's numba workers
    compare(args)
    if args.detail:
        detail(args)


def detail(args):

    from elmp.policy.networks import PolicyNet, ball_query_cost, count_parameters, flops_per_step
    from elmp.policy.observation import ObservationBuilder, stack_statics
    from elmp.policy.pointnet2 import farthest_point_sample
    from elmp.policy.presets import get_preset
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
        t_fps = timeit(lambda: farthest_point_sample(xyz, net.cfg.options.sa1.n_centres), args.repeats)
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
