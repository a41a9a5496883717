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
