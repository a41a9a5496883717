"""Problem sets and robots: sample, import, the held-out benchmark sets, the robots elmp knows."""

from __future__ import annotations

import sys
import time

from elmp.cli.common import check_count, printable, progress_bar, seed_arg


def cmd_problems(args) -> int:
    from elmp.problems.io import ProblemSet, save_problems
    from elmp.problems.sampling import sample_problems

    check_count(args.n)
    t0 = time.perf_counter()
    with progress_bar(args.n, f"sampling {args.env}") as bar:
        task = []  # the bar appears with the first problem, after the arguments were checked

        def tick(i):
            if not task:
                task.append(bar.add_task("sample", total=args.n, rate=""))
            dt = time.perf_counter() - t0
            bar.update(task[0], completed=i, rate=f"{1000 * dt / i:.1f} ms/problem")

        problems = sample_problems(args.env, args.n, args.seed, tool=args.tool, hard=args.hard, progress=tick)
    dt = time.perf_counter() - t0
    from elmp.robot.description import robot_ref

    save_problems(ProblemSet(problems, robot=robot_ref()), args.out)  # (main's robot context: --robot)
    print(
        f"wrote {len(problems)} {'hard ' if args.hard else ''}{args.env} problems to {args.out} "
        f"({1000 * dt / len(problems):.1f} ms/problem, seed {args.seed})"
    )
    return 0


def cmd_import_problems(args) -> int:
    from elmp.problems.importers import import_problem_files
    from elmp.problems.io import save_problems

    ps = import_problem_files(args.paths, args.format)
    for p in ps.problems:
        for w in p.extras.get("import_warnings", []):
            print(printable(f"warning: {p.id}: {w}"), file=sys.stderr)
    summary = None
    if not args.no_check:
        from elmp.problems.importers import check_imported, summarize_checks

        summary = summarize_checks(check_imported(ps))
    save_problems(ps, args.out)
    envs = sorted({p.env for p in ps.problems})
    print(f"imported {len(ps.problems)} problems ({', '.join(envs)}) from {len(args.paths)} file(s) to {args.out}")
    if summary is not None:
        why = ", ".join(f"{k} {v}" for k, v in summary["reasons"].items()) or "none"
        n, m = summary["n"], summary["planner_env_margin"]
        print(f"  mesh checker: {summary['valid']}/{n} valid at start and goal; rejected: {why}")
        print(f"  planners' sphere model ({100 * m:g} cm margin): start valid {summary['planner_start_valid']}/{n}, "
              f"goal valid {summary['planner_goal_valid']}/{n}")  # fmt: skip
    return 0


def cmd_benchmark_sets(args) -> int:
    from elmp.evaluation.benchmark_sets import SETS, write_benchmark_sets

    sets = args.sets or list(SETS)
    n_total = args.n_per_env * sum(len(SETS.get(s, ())) for s in sets)
    command = " ".join(["elmp", "benchmark-sets"] + sys.argv[2:]) if sys.argv[1:2] == ["benchmark-sets"] else None
    t0 = time.perf_counter()
    if args.quiet or n_total == 0:
        m = write_benchmark_sets(args.out, args.n_per_env, args.seed, sets, args.workers, command=command)
    else:
        with progress_bar(n_total, "sampling benchmark sets") as bar:
            task = bar.add_task("sample", total=n_total, rate="")

            def tick(k, total):
                el = time.perf_counter() - t0
                bar.update(task, completed=k, rate=f"{1000 * el / k:.0f} ms/problem")

            m = write_benchmark_sets(args.out, args.n_per_env, args.seed, sets, args.workers, tick, command)
    for s in m["sets"]:
        seeds = ", ".join(f"{p['env']} {p['seed']}" for p in s["parts"])
        print(f"  {s['file']:<13} {s['n']:>5} problems ({seeds})")
    print(f"wrote {len(m['sets'])} held-out set(s), README.md and manifest.json to {args.out} "
          f"in {time.perf_counter() - t0:.0f} s")  # fmt: skip
    return 0


def cmd_robots(args) -> int:
    from elmp.robot.description import ROBOTS, get_robot

    for name, path in ROBOTS.items():
        r = get_robot(name)
        ik = r.analytic_ik or "numerical (damped least squares)"
        grip = f"end effector {', '.join(r.gripper_links)}" + ("" if r.gripper_frames else " (no gripper joints)")
        print(f"{name:8s} {r.dof} joints, TCP on {r.frame_names[r.parent[r.frame_index(r.tcp)]]}, {grip}, IK {ik}")
        print(f"         {path}")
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


def register(sub) -> None:
    """Add this group's verbs to the subparsers ``sub``."""
    s = sub.add_parser(
        "problems",
        help="sample a problem set",
        description="Sample planning problems of a "
        "scene family (tabletop, cubby, dresser, cabinet, bin, or mixed) and write a problem file.",
    )
    s.add_argument("--env", required=True)
    s.add_argument("--n", type=int, required=True, help="number of problems")
    s.add_argument("--seed", type=seed_arg, default=0)
    s.add_argument("--tool", default="random", help="random (default), none, or a tool name such as wrench-3")
    s.add_argument("--hard", action="store_true", help="targets with the tool/EE -3..10 cm from obstacles")
    s.add_argument("--robot", help="a robot of elmp robots or a robot description file (default panda)")
    s.add_argument("--out", required=True)
    s.set_defaults(func=cmd_problems, outputs=("out",))

    s = sub.add_parser(
        "import-problems",
        help="convert external problem sets",
        description="Convert robometrics YAML or MoveIt scene+request YAML pairs to a problem file.",
    )
    s.add_argument("paths", nargs="+")
    s.add_argument("--format", required=True, choices=["robometrics", "moveit"])
    s.add_argument("--out", required=True)
    s.add_argument("--seed", type=seed_arg, default=0, help="unused; accepted for uniformity")
    s.add_argument(
        "--no-check",
        action="store_true",
        help="skip checking each start and goal (mesh checker; the planners' sphere model), recorded in "
        "extras.import_check",
    )
    s.set_defaults(func=cmd_import_problems, outputs=("out",))

    s = sub.add_parser(
        "benchmark-sets",
        help="write the held-out benchmark sets (reserved seeds)",
        description="Sample the held-out benchmark sets with reserved seeds (9000-9999; training refuses them), random "
        "tools, into DIR: heldout.json (tabletop/cubby/dresser, N each: 1800 at the default N=600; seeds B, B+1, "
        "B+2), hard.json (the same families, hard targets, N each; seeds B+100..B+102), cabinet.json (N; seed "
        "B+200) and bin.json (N; seed B+300), with B = --seed (default 9000), plus README.md and manifest.json.",
    )
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--n-per-env", type=int, default=600, help="problems per environment of each set (default 600)")
    s.add_argument("--seed", type=seed_arg, default=9000, help="base seed B, 9000-9697 (default 9000)")
    s.add_argument("--sets", nargs="+", choices=["heldout", "hard", "cabinet", "bin"], help="only these sets")
    s.add_argument("--workers", type=int, default=1, help="sampling processes (the sets do not depend on it)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_benchmark_sets)

    s = sub.add_parser("robots", help="the robots elmp knows",
                       description="List the robots that ship with elmp (a problem file's \"robot\", --robot NAME); "
                       "any other arm is a URDF plus a description file (--robot FILE.yaml).")  # fmt: skip
    s.add_argument("--seed", type=seed_arg, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_robots)

    s = sub.add_parser(
        "robot",
        help="describe the robot model",
        description="Print the robot's frames, its fitted collision spheres and their coverage.",
    )
    s.add_argument("--robot", default="panda")
    s.add_argument("--seed", type=seed_arg, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_robot)
