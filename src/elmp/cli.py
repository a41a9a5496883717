"""The ``elmp`` command line: one verb per stage, each a thin wrapper over a library function.

Every verb has ``--help`` and ``--seed``; failures caused by the input exit with status 2 and a
one-line reason naming the field and the file.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from elmp.errors import InputError

EXIT_INPUT = 2


def _progress(total: int, label: str):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn(label),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        transient=False,
    )


def cmd_problems(args) -> int:
    from elmp.problems.io import ProblemSet, save_problems
    from elmp.problems.sampling import sample_problems

    if args.n <= 0:
        raise InputError(f"must be positive, got {args.n}", "--n")
    t0 = time.perf_counter()
    with _progress(args.n, f"sampling {args.env}") as bar:
        task = bar.add_task("sample", total=args.n, rate="")

        def tick(i):
            dt = time.perf_counter() - t0
            bar.update(task, completed=i, rate=f"{1000 * dt / i:.1f} ms/problem")

        problems = sample_problems(args.env, args.n, args.seed, tool=args.tool, hard=args.hard, progress=tick)
    dt = time.perf_counter() - t0
    save_problems(ProblemSet(problems), args.out)
    print(
        f"wrote {len(problems)} {'hard ' if args.hard else ''}{args.env} problems to {args.out} "
        f"({1000 * dt / len(problems):.1f} ms/problem, seed {args.seed})"
    )
    return 0


def cmd_import_problems(args) -> int:
    from elmp.problems.importers import import_problem_files
    from elmp.problems.io import save_problems

    ps = import_problem_files(args.paths, args.format)
    save_problems(ps, args.out)
    envs = sorted({p.env for p in ps.problems})
    print(f"imported {len(ps.problems)} problems ({', '.join(envs)}) from {len(args.paths)} file(s) to {args.out}")
    return 0


def cmd_generate_data(args) -> int:
    from elmp.data.generate import GenerateConfig, SampleSpec, generate
    from elmp.experts.planners import PlannerConfig

    if args.problems:
        from elmp.problems.io import load_problems

        source = load_problems(args.problems)
    elif args.env:
        if args.n is None:
            raise InputError("--n is required with --env", "--n")
        source = SampleSpec(args.env, args.n, args.seed, args.tool, args.hard)
    else:
        raise InputError("give --problems FILE or --env ENV --n N", "--problems")
    cfg = GenerateConfig(
        planner=PlannerConfig(planner=args.planner, time_limit=args.time_limit),
        workers=args.workers,
        shard_size=args.shard_size,
        seed=args.seed,
        backend=args.backend,
    )
    if args.merge:
        from elmp.data.generate import merge_partial

        n_ok, n_rej = merge_partial(args.out, cfg)
        print(f"{args.out}: merged what was on disk: {n_ok} trajectories, {n_rej} rejected tasks; rerun to resume")
        return 0
    s = generate(source, args.out, cfg, progress=not args.quiet)
    rej = ", ".join(f"{k} {v}" for k, v in s.rejected.most_common()) or "none"
    print(
        f"{args.out}: planned {s.done} new tasks ({s.skipped} already done): {s.succeeded} trajectories, "
        f"rejected: {rej}; {s.wall_s:.1f} s, {s.per_hour:,.0f} trajectories/hour with {args.workers} workers"
    )
    return 0


def cmd_robot(args) -> int:
    from elmp.robot.description import get_robot
    from elmp.robot.spheres import sphere_model

    robot = get_robot(args.robot)
    sm = sphere_model(robot)
    print(f"robot {robot.name}: {robot.dof} joints, {len(robot.frame_names)} frames, TCP '{robot.tcp}'")
    print(
        f"sphere model: {sm.count} spheres, radii {sm.radii.min():.3f}-{sm.radii.max():.3f} m, "
        f"{len(sm.link_pairs)} self-collision link pairs"
    )
    for link in sm.links:
        print(
            f"  {link:20s} {int((sm.link == sm.links.index(link)).sum()):3d} spheres, "
            f"coverage {1000 * sm.coverage[link]:.2f} mm"
        )
    return 0


def cmd_train_bc(args) -> int:
    from elmp.training.bc import BCConfig, train_bc

    cfg = BCConfig(
        data=args.data, out=args.out, preset=args.preset, kind=args.kind, epochs=args.epochs,
        max_steps=args.max_steps, batch_size=args.batch_size, lr=args.lr, lr_decay=args.lr_decay,
        lr_decay_steps=args.lr_decay_steps, amp=args.amp, seed=args.seed, data_seed=args.data_seed,
        val_every=args.val_every, val_n=args.val_n, val_steps=args.val_steps, val_problems=args.val_problems,
        checkpoint_every=args.checkpoint_every, log_dir=args.log_dir, device=args.device, threads=args.threads,
        progress=not args.quiet, resume=not args.restart, init=args.init,
    )  # fmt: skip
    t0 = time.perf_counter()
    ck = train_bc(cfg)
    if int(os.environ.get("RANK", "0")) == 0:
        m = ck.get("metrics", {})
        val = f", validation success {m['val_success']:.1%}" if "val_success" in m else ""
        print(f"trained {cfg.kind} ({cfg.preset}) to step {ck['step']} ({ck['epoch']:.2f} epochs) in "
              f"{time.perf_counter() - t0:.0f} s{val}; checkpoint {cfg.out}")  # fmt: skip
    return 0


def cmd_view(args) -> int:
    from elmp.viz.viewer import main_view

    return main_view(args.traj, args.problems, args.html, args.host, args.port, args.spheres)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="elmp", description="Tool-aware neural motion planning for robot arms.")
    sub = p.add_subparsers(dest="verb", required=True, metavar="VERB")

    s = sub.add_parser(
        "problems",
        help="sample a problem set",
        description="Sample planning problems of a "
        "scene family (tabletop, cubby, dresser, cabinet, bin, or mixed) and write a problem file.",
    )
    s.add_argument("--env", required=True)
    s.add_argument("--n", type=int, required=True, help="number of problems")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--tool", default="random", help="random (default), none, or a tool name such as wrench-3")
    s.add_argument("--hard", action="store_true", help="targets with the tool/EE -3..10 cm from obstacles")
    s.add_argument("--out", required=True)
    s.set_defaults(func=cmd_problems)

    s = sub.add_parser(
        "import-problems",
        help="convert external problem sets",
        description="Convert robometrics YAML or MoveIt scene+request YAML pairs to a problem file.",
    )
    s.add_argument("paths", nargs="+")
    s.add_argument("--format", required=True, choices=["robometrics", "moveit"])
    s.add_argument("--out", required=True)
    s.add_argument("--seed", type=int, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_import_problems)

    s = sub.add_parser(
        "generate-data",
        help="expert trajectories (resumable)",
        description="Plan expert trajectories with OMPL in worker processes and write a sharded, resumable HDF5 "
        "file. Rerun the same command to resume after an interruption.",
    )
    s.add_argument("--problems", help="a problem file (elmp.problems/1)")
    s.add_argument("--env", help="or sample problems on the fly: tabletop, cubby, dresser, cabinet, bin, mixed")
    s.add_argument("--n", type=int, help="number of problems to sample (with --env)")
    s.add_argument("--tool", default="random")
    s.add_argument("--hard", action="store_true")
    s.add_argument("--out", required=True)
    s.add_argument("--planner", default="rrtconnect", help="rrtconnect (default), bitstar, aitstar")
    s.add_argument("--time-limit", type=float, default=2.0, help="planner budget per problem (s)")
    s.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    s.add_argument("--shard-size", type=int, default=64)
    s.add_argument("--backend", default="local", choices=["local", "ray"])
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument(
        "--merge",
        action="store_true",
        help="merge the shards on disk into OUT now (a usable partial dataset) and exit; rerun to resume",
    )
    s.set_defaults(func=cmd_generate_data)

    s = sub.add_parser(
        "train-bc",
        help="behaviour-cloning pre-training",
        description="Train a policy network on expert trajectories (BC loss: action + FK-sphere term). Rerun the "
        "same command to resume from OUT; under torchrun it trains data-parallel.",
    )
    s.add_argument("--data", required=True, help="expert HDF5 from generate-data")
    s.add_argument("--out", required=True, help="checkpoint path (.pt); <stem>.best.pt and <stem>.logs/ beside it")
    s.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    s.add_argument("--kind", default="elmp", choices=["elmp", "mpinets", "bbox"])
    s.add_argument("--epochs", type=float, default=1.0)
    s.add_argument("--max-steps", type=int, help="stop after this many steps (overrides --epochs)")
    s.add_argument("--batch-size", type=int, help="per process; default: the preset's")
    s.add_argument("--lr", type=float, default=1e-4)
    s.add_argument("--lr-decay", type=float, default=0.5, help="factor per --lr-decay-steps")
    s.add_argument("--lr-decay-steps", type=int, default=20_000)
    s.add_argument("--amp", default="auto", choices=["auto", "none", "bf16", "fp16"])
    s.add_argument("--val-every", type=int, default=1000)
    s.add_argument("--val-n", type=int, default=32, help="held-out validation problems (0: none)")
    s.add_argument("--val-steps", type=int, default=100)
    s.add_argument("--val-problems", help="a problem file for validation instead of sampled problems")
    s.add_argument("--checkpoint-every", type=int, default=500)
    s.add_argument("--log-dir")
    s.add_argument("--device", default="cpu")
    s.add_argument("--threads", type=int)
    s.add_argument("--init", help="start from this checkpoint's weights")
    s.add_argument("--restart", action="store_true", help="ignore an existing OUT instead of resuming it")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--data-seed", type=int, default=0, help="seed of the observation point samples")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_train_bc)

    s = sub.add_parser(
        "view",
        help="web viewer of trajectories",
        description="Show trajectories in their scenes: an interactive viser server on HOST:PORT (127.0.0.1 "
        "unless told otherwise), or with --html a self-contained page.",
    )
    s.add_argument("traj", nargs="*", help="trajectory files (elmp.trajectory/1); none: the problems at their start")
    s.add_argument("--problems", help="the problem file the trajectories belong to")
    s.add_argument("--html", help="write a self-contained HTML page here instead of serving")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8080)
    s.add_argument("--spheres", action="store_true", help="draw the collision spheres")
    s.add_argument("--seed", type=int, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_view)

    s = sub.add_parser(
        "robot",
        help="describe the robot model",
        description="Print the robot's frames, its fitted collision spheres and their coverage.",
    )
    s.add_argument("--robot", default="panda")
    s.add_argument("--seed", type=int, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_robot)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as e:
        print(f"elmp {args.verb}: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except FileNotFoundError as e:
        print(f"elmp {args.verb}: error: {e.filename}: no such file", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
