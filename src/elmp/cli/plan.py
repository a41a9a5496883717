"""Planning and judging: plan, evaluate, report, compare, export, view, the demo and the server."""

from __future__ import annotations

import os
import sys
import time

from elmp.cli.common import Terminated, eval_progress, exit_status, load_eval_problems, printable, seed_arg, where
from elmp.cli.options import (
    add_cloud_options,
    add_planner_options,
    add_scale_options,
    planner_from_args,
    with_scene_cloud,
)
from elmp.errors import InputError


def cmd_plan(args) -> int:
    from elmp.evaluation.runner import write_trajectories

    problems = with_scene_cloud(args, load_eval_problems(args.problems, args.index))  # (--index: that one alone)
    indices = [args.index] if args.index is not None else list(range(len(problems)))
    planner = planner_from_args(args)
    ctx, tick = eval_progress(args.quiet, len(problems), f"planning ({planner.name})")
    t0 = time.perf_counter()
    from elmp.api import plan_and_finish

    with ctx:  # every result verified and timed
        trajs = plan_and_finish(planner, problems, args.seed, args.velocity_scale, args.acceleration_scale,
                                progress=None if tick is None else (lambda k: tick("plan", k, len(problems))),
                                indices=indices)  # fmt: skip
    wall = time.perf_counter() - t0
    write_trajectories(args.out, trajs)
    ok = sum(bool(t.success) for t in trajs)
    times = [t.planning_time_s for t in trajs if t.planning_time_s is not None]
    mean_t = f", mean solution time {sum(times) / len(times):.3f} s" if times else ""
    by = sorted({t.result.verified_by for t in trajs})
    print(f"{planner.name}: planned {len(trajs)} problem(s), {ok} verified success(es) ({', '.join(by)}){mean_t}; "
          f"{wall:.1f} s wall; wrote {args.out}")  # fmt: skip
    for t in trajs:
        if not t.success:
            print(printable(f"  {t.problem_id}: {t.status}{where(t)}"))
    return exit_status(trajs)


def cmd_evaluate(args) -> int:
    from elmp.evaluation.runner import (
        evaluate_resumable,
        journal_path,
        metrics_document,
        summary_table,
        write_metrics,
        write_records,
    )

    problems = with_scene_cloud(args, load_eval_problems(args.problems))
    planner = planner_from_args(args)
    journal = journal_path(args.json)
    ctx, tick = eval_progress(args.quiet, len(problems), f"evaluating {planner.name}")
    with ctx:
        ev = evaluate_resumable(problems, planner, journal, seed=args.seed, workers=args.workers, progress=tick,
                                restart=args.restart, chunk=args.chunk)  # fmt: skip
    if ev.timing.get("resumed"):
        print(f"resumed: {ev.timing['resumed']} of {len(problems)} problems from {journal}", file=sys.stderr)
    doc = metrics_document(ev, problems_path=args.problems, seed=args.seed)
    write_metrics(args.json, doc)
    if args.records:
        write_records(args.records, ev.records)
    if args.trajectories:
        from elmp.evaluation.runner import write_trajectories
        from elmp.timing import with_timing

        write_trajectories(args.trajectories, [with_timing(t) for t in ev.trajectories])  # (verified by evaluate)
    os.remove(journal)  # every output is written: nothing left to resume
    print(printable(summary_table(doc)))
    if doc["n_training_seed_problems"]:
        print(f"note: {doc['n_training_seed_problems']} of {doc['n']} problems are sampled from seeds outside the "
              "held-out range 9000-9999 (see elmp benchmark-sets)")  # fmt: skip
    print(f"wrote {args.json}" + (f" and {args.records}" if args.records else ""))
    return exit_status(ev.trajectories)


def cmd_report(args) -> int:
    from elmp.evaluation.report import write_report

    for path in args.metrics:
        if not os.path.exists(path):
            raise InputError(f"{path}: no such file", "metrics")
    written = write_report(args.metrics, args.out, labels=args.labels, plots=not args.no_plots)
    from elmp.evaluation.report import comparability_warnings, load_metrics

    docs = [load_metrics(p) for p in args.metrics]
    for w in comparability_warnings(args.labels or [os.path.basename(p) for p in args.metrics], docs):
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {written[0]} and {len(written) - 1} plot(s) to {args.out} from {len(args.metrics)} metrics file(s)")
    return 0


def cmd_compare(args) -> int:
    from elmp.evaluation.metrics import paired_comparison
    from elmp.evaluation.runner import read_records

    a, b = read_records(args.a), read_records(args.b)
    la, lb = args.labels or (os.path.basename(args.a), os.path.basename(args.b))
    rows = [paired_comparison(a, b, key) for key in args.keys]
    if args.json:
        import json

        from elmp.files import atomic_write_text

        atomic_write_text(args.json, json.dumps({"a": args.a, "b": args.b, "comparisons": rows}, indent=1) + "\n")
    w = max(len(k) for k in args.keys) + 2
    print(f"paired on {rows[0]['n']} common problems: A = {la}, B = {lb}")
    print(f"{'outcome':<{w}}{'A %':>8}{'B %':>8}{'only A':>8}{'only B':>8}{'p (McNemar)':>13}")
    for r in rows:
        rates = f"{100 * r['a']:>8.1f}{100 * r['b']:>8.1f}"
        print(f"{r['key']:<{w}}{rates}{r['only_a']:>8}{r['only_b']:>8}{r['p_value']:>13.3g}")
    return 0


def cmd_export(args) -> int:
    from elmp.files import atomic_write_text
    from elmp.timing import export_text, reverified_for_export
    from elmp.viz.scene_data import load_trajectories

    trajs = load_trajectories(args.trajectory)
    if args.index is None and len(trajs) > 1:
        raise InputError(f"{args.trajectory} holds {len(trajs)} trajectories: pick one with --index", "--index")
    i = args.index or 0
    if not 0 <= i < len(trajs):
        raise InputError(f"out of range: {args.trajectory} holds {len(trajs)} trajectories", "--index")
    t = trajs[i]
    if args.problems is None and not args.trust_file:
        raise InputError("give the problem file the trajectory was planned for (--problems FILE): the path is "
                         "verified again before a controller gets it, or pass --trust-file to export it unchecked",
                         "--problems")  # fmt: skip
    problem = None
    if args.problems is not None:
        ps = load_eval_problems(args.problems)
        match = [p for p in ps if p.id == t.problem_id]
        if not match:
            raise InputError(f"no problem with id {printable(t.problem_id)!r} in {args.problems}", "--problems")
        problem = match[0]
    t, note = reverified_for_export(
        t, problem, velocity_scale=args.velocity_scale, acceleration_scale=args.acceleration_scale
    )
    pid = printable(t.problem_id)
    if problem is not None and not t.success:
        why = f"{t.status}{where(t)}"
        print(printable(f"elmp export: {pid} failed verification: {why}; nothing written"), file=sys.stderr)
        return 3
    if args.rate is not None:
        from elmp.timing import at_rate

        t = at_rate(t, args.rate)
        note += f"; resampled at {args.rate:g} Hz from {t.extras['waypoints']} waypoints"
    atomic_write_text(args.out, export_text(t, args.format))
    dur = float(t.extras["time_from_start"][-1])
    print(printable(f"wrote {args.out}: {pid}, {len(t.configurations)} points over {dur:.2f} s ({args.format}); "
                    f"{note}"))  # fmt: skip
    if problem is None:
        print(f"  warning: {pid} was not verified here (--trust-file): check it before running it on a robot",
              file=sys.stderr)  # fmt: skip
    return 0


def cmd_view(args) -> int:
    from elmp.viz.viewer import main_view

    if args.scene_cloud is not None and args.problems is None:
        raise InputError("--scene-cloud replaces the scenes of --problems FILE: give both", "--scene-cloud")
    return main_view(args.traj, args.problems, args.html, args.host, args.port, args.spheres,
                     scenes=lambda ps: with_scene_cloud(args, ps))  # fmt: skip


def cmd_demo(args) -> int:
    from elmp.demo import FAMILIES, demo_table, run_demo

    ctx, tick = eval_progress(args.quiet, len(args.envs or FAMILIES) * args.n_per_env, "demo")
    with ctx:
        r = run_demo(checkpoint=args.checkpoint, n_per_env=args.n_per_env, envs=args.envs or FAMILIES,
                     html=None if args.no_html else args.html, max_steps=args.max_steps, seed=args.seed,
                     threads=args.threads, progress=tick, planner=args.planner)  # fmt: skip
    print(f"model: {r.checkpoint}")
    print(demo_table(r))
    if args.json:
        from elmp.evaluation.runner import write_metrics

        write_metrics(args.json, r.metrics)
    where = f"; viewer page {r.html} (open it in a browser)" if r.html else ""
    print(f"demo took {r.timing['total_s']:.1f} s{where}")
    return 0


def cmd_serve(args) -> int:
    from elmp.serve import serve

    if args.host not in ("127.0.0.1", "localhost", "::1") and not args.allow_remote:
        raise InputError(f"{args.host} is not a loopback address: the server has no authentication; pass "
                         "--allow-remote to listen there anyway", "--host")  # fmt: skip
    if not 1 <= args.port <= 65535:
        raise InputError(f"must be 1 to 65535, got {args.port}", "--port")
    if not args.max_body_mb > 0:
        raise InputError(f"must be positive, got {args.max_body_mb}", "--max-body-mb")
    import contextlib

    # uvicorn answers the request in flight, then re-raises the signal that stopped it: a clean stop
    with contextlib.suppress(Terminated, KeyboardInterrupt):
        options = {"compile": True} if args.compile else {}
        serve(args.host, args.port, args.planner, args.checkpoint, int(args.max_body_mb * 2**20), **options)
    print("elmp serve: stopped (every request answered)", file=sys.stderr)
    return 0


def register(sub) -> None:
    """Add this group's verbs to the subparsers ``sub``."""
    s = sub.add_parser(
        "plan",
        help="plan one or more problems",
        description="Plan the problems of a problem file (or only --index I, 0-based) and write a trajectory file "
        "(elmp.trajectory/1): one object for one problem, a JSON list for several. Every result is verified by the "
        "continuous mesh check of the executed path: 'success' and 'status' are its verdict (the planner's own "
        "opinion is 'planner_success'). Exit "
        "status 0: all succeeded; 3: written, some did not; 2: malformed input (nothing written).",
    )
    s.add_argument("--problems", required=True, help="a problem file (elmp.problems/1)")
    s.add_argument("--index", type=int, help="plan only this problem (0-based position in the file)")
    s.add_argument("--out", required=True, help="trajectory file to write")
    add_scale_options(s)
    add_cloud_options(s)
    add_planner_options(s)
    s.set_defaults(func=cmd_plan, outputs=("out",))

    s = sub.add_parser(
        "evaluate",
        help="the MpiNets-protocol metrics",
        description="Plan every problem of a problem file and judge each trajectory by the mesh-based checker (robot + "
        "tool, the whole executed path checked continuously): success (< 1 cm, < 15 deg, no collision), collision, "
        "smoothness (SPARC), accuracy, path lengths, solution and cold-start time, overall and per environment. "
        "Prints a short table and writes the metrics file (the keys of docs/formats.md + extras such as "
        "throughput). Progress is journalled beside the metrics file: rerun the same command after an "
        "interruption to plan only what is left.",
    )
    s.add_argument("--problems", required=True, help="a problem file (elmp.problems/1), e.g. from benchmark-sets")
    s.add_argument("--json", required=True, help="metrics file to write")
    s.add_argument("--records", help="also write one record per problem (JSONL)")
    s.add_argument("--trajectories", help="also write every trajectory (a trajectory file)")
    s.add_argument("--restart", action="store_true", help="ignore the journal of an interrupted run of this "
                   "evaluation (JSON.partial.jsonl) instead of resuming it")  # fmt: skip
    s.add_argument("--chunk", type=int, default=32, help="problems planned between journal writes (default 32): an "
                   "interruption loses at most one chunk")  # fmt: skip
    add_cloud_options(s)
    add_planner_options(s)
    s.set_defaults(func=cmd_evaluate, outputs=("json", "records", "trajectories"))

    s = sub.add_parser(
        "report",
        help="Markdown tables and plots from metrics files",
        description="Write DIR/report.md with tables shaped like the paper's Tables I-III (metrics per method; "
        "success per environment with solution and cold-start time; tool collisions on standard vs hard problems "
        "where the inputs hold both) and per-environment breakdowns, plus PNG bar plots.",
    )
    s.add_argument("metrics", nargs="+", help="metrics files written by elmp evaluate --json")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--labels", nargs="+", help="row names, one per metrics file (default: the planner names); "
                   "in Table III, files with one label are one method (its standard and hard sets)")  # fmt: skip
    s.add_argument("--no-plots", action="store_true", help="tables only")
    s.add_argument("--seed", type=seed_arg, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_report)

    s = sub.add_parser(
        "compare",
        help="paired comparison of two planners on the same problems (exact McNemar test)",
        description="Compare two record files (elmp evaluate --records) problem by problem: for each outcome, "
        "both rates, the problems where only one planner has it, and the exact McNemar p-value. On a few hundred "
        "problems, rates a few points apart overlap in their intervals; the paired test says whether the "
        "problems that differ lean one way.",
    )
    s.add_argument("a", help="records file of planner A (JSONL)")
    s.add_argument("b", help="records file of planner B, the same problems")
    s.add_argument("--keys", nargs="+", default=["success", "env_collision", "tool_collision"],
                   help="outcomes to compare, yes/no fields of the records (default: success env_collision "
                   "tool_collision; also self_collision, smooth)")  # fmt: skip
    s.add_argument("--labels", nargs=2, metavar=("A", "B"), help="names for the two planners")
    s.add_argument("--json", help="also write the comparisons to this file")
    s.add_argument("--seed", type=seed_arg, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_compare, outputs=("json",))

    s = sub.add_parser(
        "export",
        help="a timed trajectory for a controller (MoveIt YAML or CSV)",
        description="Write one trajectory of a trajectory file (from elmp plan: verified and timed within the "
        "datasheet limits) as a MoveIt moveit_msgs/RobotTrajectory YAML (joint_trajectory: joint_names, points with "
        "positions, velocities, accelerations, time_from_start) or a CSV.",
    )
    s.add_argument("trajectory", help="a trajectory file (elmp.trajectory/1)")
    s.add_argument(
        "--problems",
        help="the problem file it was planned for: the path is verified again (continuous "
        "check) and timed within the limits before it is written; exit 3 and nothing written if it fails",
    )
    s.add_argument(
        "--trust-file",
        action="store_true",
        help="without --problems: export the file's path unverified "
        "(its arrays, joint limits and times are still checked)",
    )
    s.add_argument("--format", required=True, choices=["moveit", "csv"])
    add_scale_options(s)
    s.add_argument("--out", required=True)
    s.add_argument("--index", type=int, help="which trajectory of a file with several (0-based)")
    s.add_argument("--rate", type=float, help="resample at this rate (Hz, e.g. 1000 for a 1 kHz controller): "
                   "points of the verified curve at fixed times, the first and last exactly the waypoints")  # fmt: skip
    s.add_argument("--seed", type=seed_arg, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_export, outputs=("out",))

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
    add_cloud_options(s)
    s.add_argument("--seed", type=seed_arg, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_view, outputs=("html",))

    s = sub.add_parser(
        "demo",
        help="plan, check and draw fresh problems with the shipped model",
        description="Load the model shipped with elmp (or --checkpoint), sample N held-out problems with random tools "
        "in each scene family (tabletop, cubby, dresser and the unseen cabinet, bin; seeds 9900+), plan them one "
        "at a time (hybrid planner by default), judge each path with the mesh collision checker, print a table and "
        "write a self-contained viewer page.",
    )
    s.add_argument("--checkpoint", help="a policy checkpoint (default: the shipped model)")
    s.add_argument(
        "--planner",
        default="hybrid",
        choices=["hybrid", "policy"],
        help="hybrid (default: the model proposes, verification judges, RRTConnect finishes what it "
        "does not solve) or policy (the model alone, in closed loop)",
    )
    s.add_argument("--n-per-env", type=int, default=2, help="problems per scene family (default 2)")
    s.add_argument("--envs", nargs="+", help="scene families (default: all five)")
    s.add_argument("--html", default="elmp-demo.html", help="viewer page to write (default elmp-demo.html)")
    s.add_argument("--no-html", action="store_true", help="write no page")
    s.add_argument("--json", help="also write the metrics file")
    s.add_argument("--max-steps", type=int, default=150, help="rollout step cap (default 150)")
    s.add_argument("--threads", type=int, help="torch threads")
    s.add_argument(
        "--seed", type=seed_arg, default=9900, help="first seed of the held-out demo problems (default 9900)"
    )
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_demo, outputs=("json", "html"))

    s = sub.add_parser(
        "serve",
        help="a warm planning server on loopback (POST /plan, GET /health)",
        description="Keep the model, checkers and workers warm and answer POST /plan (a problem-set JSON body -> a "
        "JSON list of verified, timed trajectories, as elmp plan writes them) and GET /health. Requests are planned "
        "one at a time; SIGTERM answers the request in flight, then exits.",
    )
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8765)
    s.add_argument("--planner", default="hybrid", help="any planner of elmp plan (default hybrid)")
    s.add_argument("--checkpoint", help="the model of the learned planners (default: the shipped one)")
    s.add_argument("--max-body-mb", type=float, default=16.0, help="larger request bodies are refused (413)")
    s.add_argument(
        "--compile",
        action="store_true",
        help="learned planners: the policy step as torch.compile kernels (built while the server warms "
        "up; for a GPU: on the CPU the default numpy step is as fast)",
    )
    s.add_argument("--allow-remote", action="store_true", help="listen on a non-loopback address (no authentication)")
    s.add_argument("--robot", help="the robot the server plans for (default panda): requests for another are refused")
    s.add_argument("--seed", type=seed_arg, default=0, help="unused (each request has its own ?seed=)")
    s.set_defaults(func=cmd_serve)
