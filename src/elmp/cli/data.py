"""Training data: expert trajectories, DAgger states, teacher labels, merging expert files."""

from __future__ import annotations

import time

from elmp.cli.common import check_count, progress_bar, seed_arg
from elmp.errors import InputError

#: the generate-data flags of GenerateConfig and of its PlannerConfig
GENERATE_FLAGS = {"workers": "planning processes", "shard_size": "tasks per resumable shard",
                  "seed": "run seed: task i is planned with a seed from (seed, i)",
                  "backend": "local worker processes or a Ray cluster"}  # fmt: skip
EXPERT_FLAGS = {"planner": "the expert planner: rrtconnect, bitstar, aitstar", "time_limit": "planner budget per "
                "problem (s)"}  # fmt: skip


def cmd_generate_data(args) -> int:
    from elmp.cli.flags import config_kwargs
    from elmp.data.generate import GenerateConfig, SampleSpec, generate
    from elmp.planning.ompl import PlannerConfig

    if args.problems:
        from elmp.problems.io import load_problems

        source = load_problems(args.problems)
    elif args.env:
        if args.n is None:
            raise InputError("--n is required with --env", "--n")
        check_count(args.n)
        source = SampleSpec(args.env, args.n, args.seed, args.tool, args.hard)
    else:
        raise InputError("give --problems FILE or --env ENV --n N", "--problems")
    from elmp.robot.description import robot_ref

    cfg = GenerateConfig(planner=PlannerConfig(**config_kwargs(PlannerConfig, args, names=EXPERT_FLAGS)),
                         **config_kwargs(GenerateConfig, args, names=GENERATE_FLAGS),
                         robot=robot_ref())  # (main's robot context: --robot, else the problem file's)  # fmt: skip
    if args.merge:
        from elmp.data.generate import merge_partial

        n_ok, n_rej = merge_partial(args.out, cfg)
        print(f"{args.out}: merged what was on disk: {n_ok} trajectories, {n_rej} rejected tasks; rerun to resume")
        return 0
    s = generate(source, args.out, cfg, progress=not args.quiet, force_new=args.force_new)
    rej = ", ".join(f"{k} {v}" for k, v in s.rejected.most_common()) or "none"
    print(
        f"{args.out}: planned {s.done} new tasks ({s.skipped} already done): {s.succeeded} trajectories, "
        f"rejected: {rej}; {s.wall_s:.1f} s, {s.per_hour:,.0f} trajectories/hour with {args.workers} workers"
    )
    return 0


def cmd_dagger_problems(args) -> int:
    from collections import Counter

    from elmp.planning.registry import get_planner
    from elmp.problems.io import ProblemSet, save_problems
    from elmp.training.dagger import check_back, expert_problems, relabel_problems
    from elmp.verification.verify import verify

    back = check_back(args.back, "--back")  # before the rollouts, not after them
    problems = expert_problems(args.data, args.n, args.seed)
    planner = get_planner("policy", checkpoint=args.checkpoint, batch_size=args.batch_size, threads=args.threads)
    t0 = time.perf_counter()
    with progress_bar(len(problems), "rolling out") as bar:
        task = bar.add_task("rollout", total=len(problems), rate="")
        rollouts = planner.plan_many(problems, seed=args.seed, progress=lambda i: bar.update(task, completed=i))
    with progress_bar(len(problems), "verifying") as bar:
        task = bar.add_task("verify", total=len(problems), rate="")
        verified = []
        for i, (p, t) in enumerate(zip(problems, rollouts), 1):
            verified.append(verify(p, t)[0])
            bar.update(task, completed=i)
    statuses = Counter(str(t.status) for t in verified)
    new = relabel_problems(problems, verified, seed=args.seed, back=back, success_fraction=args.success_fraction)
    from elmp.robot.description import robot_ref

    save_problems(ProblemSet(new, robot=robot_ref()), args.out)
    shares = ", ".join(f"{k} {v}" for k, v in statuses.most_common())
    print(f"rolled out {len(problems)} problems of {args.data} ({shares}; {time.perf_counter() - t0:.0f} s); "
          f"wrote {len(new)} visited states to {args.out} — next: elmp generate-data --problems {args.out} "
          "--out VISITED.h5")  # fmt: skip
    return 0


#: the teacher-labels flags (LabelConfig)
LABEL_FLAGS = {
    "out": "the labels file (HDF5) to write", "checkpoint": "the student (default: the shipped model)",
    "envs": "families, cycled", "n": "problems to roll out on", "seed": "problem seed (a training seed)",
    "chunk": "problems per rollout batch and shard", "max_steps": "rollout step cap", "threads": "torch threads",
    "recovery": "also label, where the student collides, the hybrid's verified path from a few steps before",
    "recovery_back": "steps before the student's first colliding waypoint that a recovery path starts",
    "recovery_step": "rad: the largest joint step between a recovery path's labelled points",
    "force_new": "discard shards of another run and start over",
}  # fmt: skip


def cmd_teacher_labels(args) -> int:
    import dataclasses

    from elmp.cli.flags import config_kwargs
    from elmp.cli.options import clearance_from_args, homing_from_args
    from elmp.training.distill import LabelConfig, make_labels, summary_line

    clearance, homing = clearance_from_args(args), homing_from_args(args)  # None: the planners' defaults
    cfg = LabelConfig(
        **config_kwargs(LabelConfig, args, flags={"envs": "env"}, names=LABEL_FLAGS),
        clearance=None if clearance is None else dataclasses.asdict(clearance),
        homing=None if homing is None else dataclasses.asdict(homing),
        progress=not args.quiet,
    )
    print(summary_line(make_labels(cfg)))
    return 0


def cmd_merge_data(args) -> int:
    from elmp.data.generate import merge_files

    n_ok, n_rej = merge_files(args.paths, args.out)
    print(f"wrote {args.out}: {n_ok} trajectories ({n_rej} rejected tasks) from {len(args.paths)} files")
    return 0


def register(sub) -> None:
    """Add this group's verbs to the subparsers ``sub``."""
    s = sub.add_parser(
        "generate-data",
        help="expert trajectories (resumable)",
        description="Plan expert trajectories with OMPL in worker processes and write a sharded, resumable HDF5 "
        "file. Rerun the same command to resume after an interruption.",
    )
    s.add_argument("--problems", help="a problem file (elmp.problems/1)")
    s.add_argument("--env", help="or sample problems on the fly: tabletop, cubby, dresser, cabinet, bin, mixed")
    s.add_argument("--n", type=int, help="number of problems to sample (with --env)")
    s.add_argument("--robot", help="with --env: a robot of elmp robots or a description file (default panda; "
                   "with --problems: the file's robot)")  # fmt: skip
    s.add_argument("--tool", default="random")
    s.add_argument("--hard", action="store_true")
    s.add_argument("--out", required=True)
    from elmp.cli.flags import add_config_flags
    from elmp.data.generate import GenerateConfig
    from elmp.planning.ompl import PlannerConfig

    add_config_flags(s, PlannerConfig, EXPERT_FLAGS)
    add_config_flags(s, GenerateConfig, GENERATE_FLAGS, {"backend": ("local", "ray")}, types={"seed": seed_arg})
    s.add_argument(
        "--force-new",
        action="store_true",
        help="start OUT over (by default a rerun resumes it, and a run "
        "with other problems, planner or seed is refused)",
    )
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument(
        "--merge",
        action="store_true",
        help="merge the shards on disk into OUT now (a usable partial dataset) and exit; rerun to resume",
    )
    s.set_defaults(func=cmd_generate_data, outputs=("out",))

    s = sub.add_parser(
        "dagger-problems",
        help="states a policy visits, as problems for the expert (DAgger)",
        description="Roll a policy out on problems of an expert file, verify each rollout, and write the states "
        "it reached before it failed (a few waypoints before its first collision; where it hovered when it did not "
        "reach) as new problems with the same scene, tool, target and goal configuration. Plan them with "
        "generate-data and join them to the data with merge-data: BC then learns to recover from its own mistakes.",
    )
    s.add_argument("--data", required=True, help="the expert file whose problems the policy is rolled out on")
    s.add_argument("--checkpoint", help="the policy (default: the shipped model)")
    s.add_argument("--n", type=int, help="roll out on this many of its problems (seeded draw; default all)")
    s.add_argument("--back", type=int, nargs="+", default=[2, 5], help="take the waypoints this many before the "
                   "first collision (default 2 5)")  # fmt: skip
    s.add_argument("--success-fraction", type=float, default=0.25, help="share of successful rollouts that give "
                   "one state from their first half (default 0.25)")  # fmt: skip
    s.add_argument("--batch-size", type=int, default=20, help="rollouts per batch")
    s.add_argument("--threads", type=int, help="torch threads")
    s.add_argument("--seed", type=seed_arg, default=0, help="which problems, and which states of successes")
    s.add_argument("--out", required=True, help="the problem file to write")
    s.set_defaults(func=cmd_dagger_problems, outputs=("out",))

    s = sub.add_parser(
        "teacher-labels",
        help="states the network alone visits, labelled by the policy's step (teacher-student rounds)",
        description="Roll the network alone out on sampled training problems and label every state it visits with "
        "the configuration --planner policy (the same network with homing and the clearance projection) would step "
        "to from it. train-bc --labels regresses the network's step onto them. Written in chunks: rerun the same "
        "command to resume after a kill.",
    )
    from elmp.cli.flags import add_config_flags
    from elmp.training.distill import LabelConfig

    add_config_flags(s, LabelConfig, LABEL_FLAGS, flags={"envs": "env"}, types={"seed": seed_arg})
    from elmp.cli.options import add_clearance_options, add_homing_options

    g = s.add_argument_group("the teacher (unset: --planner policy's defaults)")
    add_clearance_options(g, "teacher: ")
    add_homing_options(g, "teacher: ")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_teacher_labels, outputs=("out",))

    s = sub.add_parser(
        "merge-data",
        help="join expert files into one",
        description="Join expert HDF5 files (generate-data's) into one file, atomically; task numbers are "
        "renumbered so that they stay unique.",
    )
    s.add_argument("paths", nargs="+", help="expert files, in order")
    s.add_argument("--out", required=True)
    s.add_argument(
        "--seed", type=seed_arg, default=0, help="unused (a merge is deterministic); accepted for uniformity"
    )
    s.set_defaults(func=cmd_merge_data, outputs=("out",))
