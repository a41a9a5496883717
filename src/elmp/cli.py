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
MAX_PROBLEMS = 1_000_000  # --n: more problems than any benchmark set, and still bounded memory


def _seed(text: str) -> int:
    """argparse type of every --seed: an integer in [0, 2^63)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not 0 <= v < 2**63:
        raise argparse.ArgumentTypeError(f"must be in [0, 2^63), got {text}")
    return v


def _check_count(n: int, flag: str = "--n") -> None:
    """A problem count: 1 to :data:`MAX_PROBLEMS` (InputError naming ``flag``)."""
    if not 1 <= n <= MAX_PROBLEMS:
        raise InputError(f"must be 1 to {MAX_PROBLEMS:,}, got {n:,}", flag)


MAX_DEPTH_PIXELS = 4096 * 4096  # a depth image larger than any camera's is refused before it is decoded
#: the output *files* of each verb (folders, such as report --out, are not listed): checked before
#: any work starts, so a bad path is found at once, not after minutes of planning
OUTPUT_FILES = {
    "problems": ("out",), "import-problems": ("out",), "generate-data": ("out",), "train-bc": ("out",),
    "finetune": ("out",), "plan": ("out",), "evaluate": ("json", "records", "trajectories"), "export": ("out",),
    "depth-cloud": ("out",), "dagger-problems": ("out",), "teacher-labels": ("out",), "merge-data": ("out",),
    "demo": ("json", "html"), "ship": ("out",), "compare": ("json",), "deploy": ("json",), "view": ("html",),
}  # fmt: skip

TRAIN_PRESETS = ("cpu", "paper")

#: the train-bc flags: every BCConfig field named here is a flag with the field's type and default
BC_FLAGS = {
    "data": "expert HDF5 from generate-data",
    "out": "checkpoint path (.pt); <stem>.best.pt and <stem>.logs/ beside it",
    "preset": "network and observation sizes",
    "kind": "network: elmp (the paper's PointNet++), mpinets, bbox, or local (scene encoded once per problem, FK "
            "keypoints per step; trains by trajectory)",
    "epochs": "passes over the data",
    "max_steps": "stop after this many steps (overrides --epochs)",
    "batch_size": "per process (kind local: trajectories); default: the preset's",
    "traj_steps": "kind local: waypoints per trajectory and step (default: all)",
    "lr": "learning rate", "lr_decay": "factor per --lr-decay-steps", "lr_decay_steps": "steps per --lr-decay",
    "grad_clip": "gradient-norm clip", "lambda_action": "weight of the action term",
    "lambda_fk": "weight of the FK sphere-centre term",
    "amp": "mixed precision: auto is bf16 on CUDA, off on CPU",
    "seed": "initialisation and batch order", "data_seed": "seed of the observation point samples",
    "val_every": "steps between validations", "val_n": "held-out validation problems (0: none)",
    "val_steps": "rollout steps of a validation problem",
    "val_problems": "a problem file for validation instead of sampled problems",
    "checkpoint_every": "steps between checkpoints", "log_dir": "CSV / TensorBoard logs (default: <stem>.logs)",
    "device": "torch device", "threads": "torch threads",
    "init": "start from this checkpoint's weights",
    "data_limit": "use only the trajectories of the data file's first N tasks (data-size ablations)",
    "goal_q": "condition the network on the goal configuration as well (the problem's, or the nearest collision-free "
              "IK solution of the target pose); not in the paper",
    "exact_clearance": "kind local: each keypoint also sees its nearest raw scene point (--init from a network "
                       "without it widens that network: same actions at step 0)",
    "labels": "teacher-labels files (teacher-student rounds; several: aggregated) whose states each step adds",
    "labels_batch": "labelled states per step", "label_weight": "weight of the teacher-label term",
    "label_focus": "the labelled states where the teacher stepped in (projection, homing) weigh 1 + this",
    "expert_weight": "weight of the expert term (0: the labels only)",
}  # fmt: skip

#: the finetune flags (APGConfig; --env, the loss weights and the switches are added beside them)
APG_FLAGS = {
    "problems": "or a problem file to draw from", "out": "the fine-tuned checkpoint (.pt)",
    "problems_fraction": "with --problems: the share of each batch from the file (the rest sampled from --env)",
    "horizon": "rollout steps per problem", "batch_size": "problems per iteration and process (default: the "
    "preset's)", "max_steps": "iterations (one batch of problems each)",
    "lr": "learning rate", "lr_decay": "factor per --lr-decay-steps", "lr_decay_steps": "iterations per --lr-decay",
    "grad_clip": "gradient-norm clip", "preset": "sets the default batch size",
    "seed": "problem seed (>= 20000: never an evaluation seed)", "tool": "random, none, or a tool name",
    "hard_fraction": "share of hard problems sampled", "amp": "mixed precision: auto is bf16 on CUDA, off on CPU",
    "clearance": "roll out and validate with the planners' clearance projection after each step (elmp.policy."
                 "clearance, default settings; its correction is not differentiated)",
    "teacher": "teacher-student: the clearance projection labels every state the network alone visits (see "
               "--w-teacher); validation judges the network alone",
    "val_every": "iterations between validations", "val_n": "validation problems (0: none)",
    "val_steps": "rollout steps of a validation problem", "val_problems": "a problem file for validation",
    "checkpoint_every": "iterations between checkpoints", "log_dir": "CSV / TensorBoard logs (default: <stem>.logs)",
    "device": "torch device", "threads": "torch threads",
}  # fmt: skip

APG_WEIGHT_FLAGS = {
    "w_target": "weight of the target term", "lambda_rot": "rotation share of the target term",
    "w_col": "weight of the collision hinges", "epsilon": "collision hinge margin (m)",
    "w_smooth": "weight of the smoothness term", "lambda_vel": "velocity share of the smoothness term",
    "lambda_acc": "acceleration share of the smoothness term",
    "w_cartesian": "> 0: APG-Cartesian (TCP path length term)",
    "w_teacher": "> 0 (with --teacher): weight of the teacher term, the squared correction the clearance projection "
                 "makes to the network's step at the state the network reached",
    "self_margins": "per-pair self-collision margins (pairs that are structurally near keep their own)",
    "target_form": "target term: squared errors (paper) or distances (a gradient that keeps its size near the "
                   "target)",
}  # fmt: skip


def _progress(total: int, label: str):
    from elmp.progress import progress_bar

    return progress_bar(label, "rate")


def cmd_problems(args) -> int:
    from elmp.problems.io import ProblemSet, save_problems
    from elmp.problems.sampling import sample_problems

    _check_count(args.n)
    t0 = time.perf_counter()
    with _progress(args.n, f"sampling {args.env}") as bar:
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


def cmd_robots(args) -> int:
    from elmp.robot.description import ROBOTS, get_robot

    for name, path in ROBOTS.items():
        r = get_robot(name)
        ik = r.analytic_ik or "numerical (damped least squares)"
        grip = f"end effector {', '.join(r.gripper_links)}" + ("" if r.gripper_frames else " (no gripper joints)")
        print(f"{name:8s} {r.dof} joints, TCP on {r.frame_names[r.parent[r.frame_index(r.tcp)]]}, {grip}, IK {ik}")
        print(f"         {path}")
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


def cmd_generate_data(args) -> int:
    from elmp.data.generate import GenerateConfig, SampleSpec, generate
    from elmp.planning.ompl import PlannerConfig

    if args.problems:
        from elmp.problems.io import load_problems

        source = load_problems(args.problems)
    elif args.env:
        if args.n is None:
            raise InputError("--n is required with --env", "--n")
        _check_count(args.n)
        source = SampleSpec(args.env, args.n, args.seed, args.tool, args.hard)
    else:
        raise InputError("give --problems FILE or --env ENV --n N", "--problems")
    from elmp.robot.description import robot_ref

    cfg = GenerateConfig(
        planner=PlannerConfig(planner=args.planner, time_limit=args.time_limit),
        workers=args.workers,
        shard_size=args.shard_size,
        seed=args.seed,
        backend=args.backend,
        robot=robot_ref(),  # (main's robot context: --robot, else the problem file's)
    )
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
    with _progress(len(problems), "rolling out") as bar:
        task = bar.add_task("rollout", total=len(problems), rate="")
        rollouts = planner.plan_many(problems, seed=args.seed, progress=lambda i: bar.update(task, completed=i))
    with _progress(len(problems), "verifying") as bar:
        task = bar.add_task("verify", total=len(problems), rate="")
        verified = []
        for i, (p, t) in enumerate(zip(problems, rollouts), 1):
            verified.append(verify(p, t)[0])
            bar.update(task, completed=i)
    statuses = Counter(t.extras["status"] for t in verified)
    new = relabel_problems(problems, verified, seed=args.seed, back=back, success_fraction=args.success_fraction)
    from elmp.robot.description import robot_ref

    save_problems(ProblemSet(new, robot=robot_ref()), args.out)
    shares = ", ".join(f"{k} {v}" for k, v in statuses.most_common())
    print(f"rolled out {len(problems)} problems of {args.data} ({shares}; {time.perf_counter() - t0:.0f} s); "
          f"wrote {len(new)} visited states to {args.out} — next: elmp generate-data --problems {args.out} "
          "--out VISITED.h5")  # fmt: skip
    return 0


def cmd_teacher_labels(args) -> int:
    from elmp.training.distill import LabelConfig, make_labels, summary_line

    more = {} if args.max_steps is None else {"max_steps": args.max_steps}
    cfg = LabelConfig(out=args.out, checkpoint=args.checkpoint, envs=tuple(args.env), n=args.n, seed=args.seed,
                      chunk=args.chunk, threads=args.threads, force_new=args.force_new, progress=not args.quiet,
                      **more)  # fmt: skip
    print(summary_line(make_labels(cfg)))
    return 0


def cmd_merge_data(args) -> int:
    from elmp.data.generate import merge_files

    n_ok, n_rej = merge_files(args.paths, args.out)
    print(f"wrote {args.out}: {n_ok} trajectories ({n_rej} rejected tasks) from {len(args.paths)} files")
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
    from elmp.config_args import config_kwargs
    from elmp.policy.checkpoint import invocation
    from elmp.training.bc import train_bc
    from elmp.training.config import BCConfig

    cfg = BCConfig(**config_kwargs(BCConfig, args), progress=not args.quiet, resume=not args.restart,
                   command=invocation())  # fmt: skip
    t0 = time.perf_counter()
    ck = train_bc(cfg)
    if int(os.environ.get("RANK", "0")) == 0:
        m = ck.get("metrics", {})
        val = f", validation success {m['val_success']:.1%}" if "val_success" in m else ""
        print(f"trained {cfg.kind} ({cfg.preset}) to step {ck['step']} ({ck['epoch']:.2f} epochs) in "
              f"{time.perf_counter() - t0:.0f} s{val}; checkpoint {cfg.out}")  # fmt: skip
    return 0


def cmd_finetune(args) -> int:
    from elmp.config_args import config_kwargs
    from elmp.policy.checkpoint import invocation
    from elmp.training.apg import train_apg
    from elmp.training.config import APGConfig, APGLossWeights

    if not args.env and not args.problems:
        raise InputError("give --env FAMILY... or --problems FILE", "env")
    w = APGLossWeights(**config_kwargs(APGLossWeights, args))
    cfg = APGConfig(**config_kwargs(APGConfig, args), envs=tuple(args.env or ()), weights=w,
                    checkpoint_steps=args.activation_checkpointing, progress=not args.quiet,
                    resume=not args.restart, command=invocation())  # fmt: skip
    t0 = time.perf_counter()
    ck = train_apg(cfg, args.checkpoint)
    if int(os.environ.get("RANK", "0")) == 0:
        m = ck.get("metrics", {})
        val = f", validation success {m['val_success']:.1%}" if "val_success" in m else ""
        print(f"APG fine-tuned to step {ck['step']} in {time.perf_counter() - t0:.0f} s{val}; checkpoint {cfg.out}")
    return 0


def cmd_depth_cloud(args) -> int:
    import io

    import numpy as np

    from elmp.files import atomic_write
    from elmp.geometry.cloud import cloud_points, depth_to_cloud, voxel_downsample
    from elmp.geometry.transforms import pose_to_matrix_np

    path = args.depth
    if not os.path.isfile(path):
        raise InputError("no such depth image", source=path)
    suffix = os.path.splitext(path)[1].lower()
    try:
        if suffix == ".npy":
            from elmp.geometry.cloud import npy_shape

            shape = npy_shape(path)
            if len(shape) != 2 or shape[0] * shape[1] > MAX_DEPTH_PIXELS:
                raise InputError(f"an array of shape {shape}; a depth image is H x W with at most "
                                 f"{MAX_DEPTH_PIXELS:,} pixels", source=path)  # fmt: skip
            depth = np.load(path, allow_pickle=False)
            scale = 1.0 if args.depth_scale is None else args.depth_scale
        elif suffix == ".png":
            from PIL import Image

            with Image.open(path) as im:
                w, h = im.size
                if w * h > MAX_DEPTH_PIXELS:
                    raise InputError(f"{w} x {h} pixels; a depth image may have at most {MAX_DEPTH_PIXELS:,}",
                                     source=path)  # fmt: skip
                depth = np.asarray(im)
            scale = 0.001 if args.depth_scale is None else args.depth_scale  # 16-bit millimetres
        else:
            raise InputError(f"unknown depth-image format {suffix or '(none)'!r}; known: .npy (metres), .png "
                             "(16-bit, millimetres)", source=path)  # fmt: skip
    except InputError:
        raise
    except Exception as e:  # the readers' own errors: one line naming the file
        raise InputError(f"not a readable {suffix} depth image: {str(e).splitlines()[0] if str(e) else e!r}",
                         source=path) from None  # fmt: skip
    if depth.dtype.kind not in "fiu":
        raise InputError(f"pixels of dtype {depth.dtype}, expected numbers", source=path)
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"must be a positive number of metres per unit, got {scale!r}", "--depth-scale")
    T = None
    if args.camera_pose is not None:
        from elmp.errors import as_unit_quaternion, as_vector

        p = as_vector(args.camera_pose[:3], 3, "--camera-pose")
        T = pose_to_matrix_np(p, as_unit_quaternion(args.camera_pose[3:], "--camera-pose"))
    pts = depth_to_cloud(depth.astype(np.float64) * scale, args.fx, args.fy, args.cx, args.cy, T,
                         max_depth=args.max_depth)  # fmt: skip
    n_valid = len(pts)
    try:
        pts = voxel_downsample(pts, args.voxel)
    except InputError as e:
        raise InputError(e.message, "--voxel") from None
    pts = cloud_points(pts, "depth")  # the limits of a scene cloud, checked before anything is written
    buf = io.BytesIO()
    np.save(buf, pts.astype(np.float32 if args.float32 else np.float64))
    atomic_write(args.out, lambda f: f.write(buf.getvalue()), binary=True)
    print(f"wrote {args.out}: {len(pts)} points (of {n_valid} valid pixels of {depth.size}); "
          f"use it with elmp plan --scene-cloud {args.out}")  # fmt: skip
    return 0


def _where(t) -> str:
    """Where and why a result failed, for one line of output."""
    col = t.extras.get("collision") or {}
    reason = t.extras.get("failure_reason")
    if reason:
        return f": {reason}"
    if "waypoint" in col:
        return f" at waypoint {col['waypoint']} ({' / '.join(map(str, col.get('pair', [])))})"
    return ""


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
    with contextlib.suppress(_Terminated, KeyboardInterrupt):
        options = {"compile": True} if args.compile else {}
        serve(args.host, args.port, args.planner, args.checkpoint, int(args.max_body_mb * 2**20), **options)
    print("elmp serve: stopped (every request answered)", file=sys.stderr)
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
        ps = _load_eval_problems(args.problems)
        match = [p for p in ps if p.id == t.problem_id]
        if not match:
            raise InputError(f"no problem with id {printable(t.problem_id)!r} in {args.problems}", "--problems")
        problem = match[0]
    t, note = reverified_for_export(
        t, problem, velocity_scale=args.velocity_scale, acceleration_scale=args.acceleration_scale
    )
    pid = printable(t.problem_id)
    if problem is not None and not t.extras.get("success"):
        why = f"{t.extras.get('status')}{_where(t)}"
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
                     scenes=lambda ps: _with_scene_cloud(args, ps))  # fmt: skip


#: CLI flag -> planner option (the registry says which planner takes which)
_PLANNER_FLAGS = {"--workers": "workers", "--time-limit": "time_limit", "--batch-size": "batch_size",
                  "--max-steps": "max_steps", "--threads": "threads", "--compile": "compile"}  # fmt: skip


def _eval_planner(args):
    """The planner of ``plan`` / ``evaluate`` from --planner / --checkpoint and their options
    (:data:`elmp.planning.registry.REGISTRY` says which planner takes which option)."""
    from elmp.planning.registry import DEFAULT_PLANNER, PLANNER_NAMES, REGISTRY, get_planner

    name = args.planner or DEFAULT_PLANNER
    if name not in REGISTRY:
        raise InputError(f"unknown planner {name!r}; known: {', '.join(PLANNER_NAMES)}", "--planner")
    entry = REGISTRY[name]
    for flag, v in (("--workers", args.workers), ("--batch-size", args.batch_size), ("--max-steps", args.max_steps)):
        if v is not None and v < 1:
            raise InputError(f"must be >= 1, got {v}", flag)
    if args.time_limit is not None and not args.time_limit > 0:
        raise InputError(f"must be positive, got {args.time_limit}", "--time-limit")
    opts = {}
    for flag, key in _PLANNER_FLAGS.items():
        v = getattr(args, key)
        if v is None:
            continue
        if key not in entry.options:
            raise InputError(f"{name} takes no {flag}", flag)
        opts[key] = v
    if "device" in entry.options:
        opts["device"] = args.device
    for key, value, flags in (("clearance", _clearance_from_args(args), _CLEARANCE_FLAGS),
                              ("homing", _homing_from_args(args), _HOMING_FLAGS)):  # fmt: skip
        if value is None:
            continue
        if key not in entry.options:
            flag = next(f for f in flags if getattr(args, f[2:].replace("-", "_"), None) is not None)
            raise InputError(f"{name} takes no {flag} (it is the learned planners')", flag)
        opts[key] = value
    if args.checkpoint:
        if not entry.learned:
            raise InputError(f"{name} is a classical planner: it takes no checkpoint (learned: hybrid, policy)",
                             "--checkpoint")  # fmt: skip
        if not os.path.exists(args.checkpoint):
            raise InputError(f"{args.checkpoint}: no such file", "--checkpoint")
    return get_planner(name, checkpoint=args.checkpoint or None, **opts)


def check_output_path(path: str, flag: str) -> None:
    """Refuse, before any work, an output path that cannot be written: a directory, a device, a
    FIFO or socket (an atomic write would replace it with a regular file), a parent that is a
    file, a parent that cannot be created or written."""
    import stat

    if os.path.isdir(path):
        raise InputError(f"{path} is a directory, not a file", flag)
    if os.path.exists(path) and not stat.S_ISREG(os.stat(path).st_mode):
        raise InputError(f"{path} is not a regular file (a device, FIFO or socket): write to a file", flag)
    parent = os.path.dirname(os.path.abspath(path))
    probe = parent
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise InputError(f"cannot create {path}: {probe} is a file", flag)
    if not os.access(probe, os.W_OK):
        raise InputError(f"cannot write {path}: {probe} is not writable", flag)


def _exit_status(trajs) -> int:
    """0 when every result is a verified success, 3 when some is not (the output was written)."""
    return 0 if all(t.extras.get("success") for t in trajs) else 3


def _eval_progress(quiet: bool, n: int, label: str):
    """(context manager, progress(stage, done, total)) for plan / evaluate; a no-op when quiet."""
    import contextlib

    if quiet:
        return contextlib.nullcontext(), None
    bar = _progress(n, label)
    tasks = {}
    t0 = time.perf_counter()

    def tick(stage, done, total):
        if stage not in tasks:
            tasks[stage] = bar.add_task(stage, total=total, rate="")
        el = time.perf_counter() - t0
        bar.update(tasks[stage], completed=done, rate=f"{stage} {done / el:.2f}/s" if el > 0 else "")

    return bar, tick


def _load_eval_problems(path: str):
    from elmp.problems.io import load_problems

    if not os.path.exists(path):
        raise InputError(f"{path}: no such file", "--problems")
    ps = load_problems(path)
    if not ps.problems:
        raise InputError("the problem file holds no problems", "--problems")
    return ps.problems


def _add_scale_options(s) -> None:
    s.add_argument(
        "--velocity-scale",
        type=float,
        help="time the path at this share of the velocity limits, (0, 1] "
        "(default: the problem's own velocity_scale, else 1)",
    )
    s.add_argument("--acceleration-scale", type=float, help="the same for the acceleration and jerk limits")


def _add_cloud_options(s) -> None:
    g = s.add_argument_group("point-cloud scene")
    g.add_argument("--scene-cloud", metavar="CLOUD", help="replace every problem's scene with this point cloud "
                   "(.npy N x 3, .ply, .pcd; metres, robot base frame, without the robot itself)")  # fmt: skip
    g.add_argument("--point-radius", type=float, metavar="M", help="radius (m) of each cloud point's ball, the margin "
                   "for the gaps between points (default: the median spacing, 2 mm - 5 cm)")  # fmt: skip


def _with_scene_cloud(args, problems):
    """The problems with their scenes replaced by --scene-cloud (unchanged without it)."""
    if getattr(args, "scene_cloud", None) is None:
        if getattr(args, "point_radius", None) is not None:
            raise InputError("--point-radius needs --scene-cloud", "--point-radius")
        return problems
    import dataclasses

    from elmp.geometry.cloud import PointCloud, load_cloud
    from elmp.types import Scene

    path = os.path.abspath(args.scene_cloud)
    try:
        cloud = PointCloud(load_cloud(path), args.point_radius, path=path)
    except InputError as e:
        if e.field == "point_cloud.point_radius":
            raise InputError(e.message, "--point-radius") from None
        raise
    return [dataclasses.replace(p, scene=Scene((), dict(p.scene.extras), cloud)) for p in problems]


def cmd_plan(args) -> int:
    from elmp.evaluation.runner import write_trajectories

    problems = _with_scene_cloud(args, _load_eval_problems(args.problems))
    if args.index is not None:
        if not 0 <= args.index < len(problems):
            raise InputError(f"out of range: {args.problems} holds {len(problems)} problems (0-{len(problems) - 1})",
                             "--index")  # fmt: skip
        indices = [args.index]
        problems = [problems[args.index]]
    else:
        indices = list(range(len(problems)))
    planner = _eval_planner(args)
    ctx, tick = _eval_progress(args.quiet, len(problems), f"planning ({planner.name})")
    t0 = time.perf_counter()
    with ctx:
        trajs = planner.plan_many(problems, seed=args.seed, progress=None if tick is None else
                                  (lambda k: tick("plan", k, len(problems))), indices=indices)  # fmt: skip
    from elmp.api import finish

    trajs = finish(problems, trajs, args.velocity_scale, args.acceleration_scale)  # every result verified and timed
    wall = time.perf_counter() - t0
    write_trajectories(args.out, trajs)
    ok = sum(bool(t.extras.get("success")) for t in trajs)
    times = [t.planning_time_s for t in trajs if t.planning_time_s is not None]
    mean_t = f", mean solution time {sum(times) / len(times):.3f} s" if times else ""
    by = sorted({str(t.extras.get("verified_by", "mesh")) for t in trajs})
    print(f"{planner.name}: planned {len(trajs)} problem(s), {ok} verified success(es) ({', '.join(by)}){mean_t}; "
          f"{wall:.1f} s wall; wrote {args.out}")  # fmt: skip
    for t in trajs:
        if not t.extras.get("success"):
            print(printable(f"  {t.problem_id}: {t.extras.get('status')}{_where(t)}"))
    return _exit_status(trajs)


def cmd_demo(args) -> int:
    from elmp.demo import FAMILIES, demo_table, run_demo

    ctx, tick = _eval_progress(args.quiet, len(args.envs or FAMILIES) * args.n_per_env, "demo")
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


def cmd_ship(args) -> int:
    from elmp.checkpoints import describe, shipped_path
    from elmp.policy.checkpoint import ship_checkpoint

    if not os.path.exists(args.checkpoint):
        raise InputError(f"{args.checkpoint}: no such file", "--checkpoint")
    out = args.out or shipped_path()
    ship_checkpoint(args.checkpoint, out, note=args.note)
    print(describe(out))
    return 0


def cmd_transfer(args) -> int:
    from elmp.policy.checkpoint import invocation
    from elmp.training.transfer import TransferConfig, run_transfer

    cfg = TransferConfig(
        checkpoint=args.checkpoint, env=args.env, out=args.out, budgets=tuple(args.budgets),
        batch_size=args.batch_size, horizon=args.horizon, apg_lr=args.apg_lr, apg_w_target=args.w_target,
        apg_target_form=args.target_form, bc_lr=args.bc_lr,
        bc_epochs=args.bc_epochs, planner=args.planner, planner_time_limit=args.time_limit,
        expert_workers=args.workers, eval_problems=args.eval_problems, n_eval=args.n_eval,
        eval_steps=args.eval_steps, planners=tuple(args.planners), threads=args.threads, progress=not args.quiet,
        command=invocation(),
    )  # fmt: skip
    curve = run_transfer(cfg)
    print(f"{'model':<10} {'planner':<8} {'success':>8} {'env col':>8} {'pos<1cm':>8} {'median pos cm':>14} "
          f"{'APG vs BC: success p':>21}")  # fmt: skip
    for pl in curve["planners"]:
        rows = [("pre", curve["pre"][pl])] + [(f"{a}-{n}", r) for a in ("apg", "bc") for n, r in curve[a][pl].items()]
        for name, r in rows:
            med = r.get("position_error_m_median")
            pair = curve["paired"][pl].get(name[4:]) if name.startswith("apg-") else None
            p = "" if pair is None else f"{pair['success']['p_value']:.3g}"
            print(f"{name:<10} {pl:<8} {r['success_rate']:>8.1%} {r['env_collision_rate']:>8.1%} "
                  f"{r['position_within_1cm']:>8.1%} {'-' if med is None else f'{100 * med:.1f}':>14} "
                  f"{p:>21}")  # fmt: skip
    print(f"wrote {os.path.join(cfg.out, 'curve.json')} and curve.png")
    return 0


def cmd_evaluate(args) -> int:
    from elmp.evaluation.runner import (
        evaluate_resumable,
        journal_path,
        metrics_document,
        summary_table,
        write_metrics,
        write_records,
    )

    problems = _with_scene_cloud(args, _load_eval_problems(args.problems))
    planner = _eval_planner(args)
    journal = journal_path(args.json)
    ctx, tick = _eval_progress(args.quiet, len(problems), f"evaluating {planner.name}")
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
    return _exit_status(ev.trajectories)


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


def cmd_benchmark_sets(args) -> int:
    from elmp.evaluation.benchmark_sets import SETS, write_benchmark_sets

    sets = args.sets or list(SETS)
    n_total = args.n_per_env * sum(len(SETS.get(s, ())) for s in sets)
    command = " ".join(["elmp", "benchmark-sets"] + sys.argv[2:]) if sys.argv[1:2] == ["benchmark-sets"] else None
    t0 = time.perf_counter()
    if args.quiet or n_total == 0:
        m = write_benchmark_sets(args.out, args.n_per_env, args.seed, sets, args.workers, command=command)
    else:
        with _progress(n_total, "sampling benchmark sets") as bar:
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


def cmd_deploy(args) -> int:
    import json

    import numpy as np

    from elmp.deploy.camera import default_cameras
    from elmp.deploy.loop import bare_policy_latency, deploy_problems, deployment_summary, summary_text
    from elmp.policy.checkpoint import load_policy

    if not os.path.exists(args.checkpoint):
        raise InputError(f"{args.checkpoint}: no such file", "--checkpoint")
    for flag, v in (("--max-steps", args.max_steps), ("--threads", args.threads)):
        if v < 1:
            raise InputError(f"must be >= 1, got {v}", flag)
    if args.n is not None:
        _check_count(args.n)
    for flag, v in (("--speed", args.speed), ("--noise", args.noise)):
        if not v >= 0:
            raise InputError(f"must be >= 0, got {v}", flag)
    problems = _load_eval_problems(args.problems)[: args.n]
    from elmp.policy.config import ClearanceConfig

    clearance = _clearance_from_args(args) or ClearanceConfig()
    from elmp.policy.config import HomingConfig

    homing = _homing_from_args(args) or HomingConfig()
    from elmp.runtime import set_threads

    set_threads(args.threads)  # torch's and the ball query's workers
    from elmp.policy.checkpoint import check_robot, load_checkpoint

    check_robot(load_checkpoint(args.checkpoint), "--checkpoint")
    policy = load_policy(args.checkpoint)
    cams = default_cameras(noise_std=args.noise, dropout=0.01 if args.noise else 0.0)
    name = "moving" if args.moving else "static"
    t0 = time.perf_counter()
    if args.quiet:
        results = deploy_problems(policy, problems, args.moving, cams, args.seed, max_steps=args.max_steps,
                                  speed=args.speed, clearance=clearance, rate_limit=args.rate_limit,
                                  homing=homing)  # fmt: skip
    else:
        with _progress(len(problems), f"deploying ({name})") as bar:
            task = bar.add_task("deploy", total=len(problems), rate="")

            def tick(i):
                bar.update(task, completed=i, rate=f"{(time.perf_counter() - t0) / i:.1f} s/problem")

            results = deploy_problems(policy, problems, args.moving, cams, args.seed, tick, max_steps=args.max_steps,
                                      speed=args.speed, clearance=clearance, rate_limit=args.rate_limit,
                                      homing=homing)  # fmt: skip
    wall = time.perf_counter() - t0
    base = np.concatenate([bare_policy_latency(policy, p, n=10) for p in problems[:4]])
    doc = deployment_summary(results, base)
    print(summary_text({name: doc}))
    print(f"{len(results)} problem(s) in {wall:.1f} s ({os.cpu_count()} CPUs, {args.threads} thread(s)); policy 30 Hz, "
          f"perception 10 Hz, {len(cams)} cameras, step cap {args.max_steps}")  # fmt: skip
    if args.json:
        out = {"format": "elmp.deploy/1", "checkpoint": args.checkpoint, "problems": args.problems,
               "moving": bool(args.moving), "seed": args.seed, "clearance": clearance.to_dict() if clearance.active
               else None, "homing": homing.to_dict() if homing.active else None, "rate_limit": bool(args.rate_limit),
               "summary": doc,
               "runs": [r.to_dict() for r in results]}  # fmt: skip
        from elmp.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(out, indent=1))
        print(f"wrote {args.json}")
    return 0


_CLEARANCE_FLAGS = (
    "--clearance-iterations",
    "--clearance-margin",
    "--clearance-step",
    "--clearance-taper",
    "--clearance-cloud-points",
    "--clearance-max-correction",
)


def _add_clearance_options(g, who: str) -> None:
    from elmp.policy.config import ClearanceConfig

    d = ClearanceConfig()
    g.add_argument(
        "--clearance-iterations",
        type=int,
        help=f"{who}gradient steps per policy step of the clearance "
        f"projection away from the observed scene cloud (default {d.iterations}; 0: the network alone)",
    )
    g.add_argument("--clearance-margin", type=float, help=f"{who}clearance the projection keeps from the cloud, m "
                   f"(default {d.margin:g})")  # fmt: skip
    g.add_argument("--clearance-step", type=float, help=f"{who}projection step size (default {d.step:g})")
    g.add_argument("--clearance-taper", type=float, help=f"{who}within this distance of the target (m) the margin "
                   f"shrinks to 0 (default {d.taper:g}; 0: never)")  # fmt: skip
    g.add_argument("--clearance-cloud-points", type=int, help=f"{who}points of each scene the projection keeps clear "
                   f"of (default {d.cloud_points}; 0: the network's observation cloud)")  # fmt: skip
    g.add_argument("--clearance-max-correction", type=float, help=f"{who}the largest change of a joint per projection "
                   f"iteration, rad (default {d.max_correction:g}; 0: unbounded)")  # fmt: skip


_HOMING_FLAGS = ("--homing-radius", "--homing-step")


def _add_homing_options(g, who: str) -> None:
    from elmp.policy.config import HomingConfig

    d = HomingConfig()
    g.add_argument(
        "--homing-radius",
        type=float,
        help=f"{who}within this distance of the target (m) step straight "
        f"to the goal configuration instead of asking the network (default {d.radius:g}; 0: never)",
    )
    g.add_argument("--homing-step", type=float, help=f"{who}the largest such step per joint, rad (default "
                   f"{d.max_step:g})")  # fmt: skip


def _homing_from_args(args):
    """The HomingConfig the --homing-* flags ask for (defaults for those not given), or None."""
    from elmp.policy.config import HomingConfig

    return _config_from_flags(args, HomingConfig, {"--homing-radius": "radius", "--homing-step": "max_step"})


def _clearance_from_args(args):
    """The ClearanceConfig the --clearance-* flags ask for (defaults for those not given), or None
    when no such flag is given (the planner's own default)."""
    from elmp.policy.config import ClearanceConfig

    return _config_from_flags(args, ClearanceConfig, {f: f[12:].replace("-", "_") for f in _CLEARANCE_FLAGS})


def _config_from_flags(args, cls, fields: dict):
    """``cls(**{field: value})`` of the flags (``{"--flag-name": "field"}``) given on the command
    line, None when none is; a bad value is an InputError naming its flag."""
    given = {f: getattr(args, flag[2:].replace("-", "_"), None) for flag, f in fields.items()}
    given = {f: v for f, v in given.items() if v is not None}
    if not given:
        return None
    try:
        return cls(**given)
    except InputError as e:
        flag = next((fl for fl, f in fields.items() if e.field and e.field.endswith("." + f)), None)
        raise InputError(e.message, flag or e.field) from e


def _add_planner_options(s) -> None:
    from elmp.planning.registry import DEFAULT_PLANNER, REGISTRY

    g = s.add_argument_group("planner")
    names = "; ".join(f"{e.name}: {e.help}" for e in REGISTRY.values())
    g.add_argument("--planner", help=f"default {DEFAULT_PLANNER}. {names}")
    g.add_argument("--checkpoint", help="the model of the learned planners (hybrid, policy); default: the model "
                   "shipped with elmp")  # fmt: skip
    g.add_argument("--time-limit", type=float, help="budget per problem (s): hybrid (default 20, all stages), OMPL "
                   "planners (default 5) and the optimizer (default 20)")  # fmt: skip
    g.add_argument("--workers", type=int, help="worker processes of the classical planners (default 1, so per-problem "
                   "times are not shared)")  # fmt: skip
    g.add_argument("--batch-size", type=int, help="policies: problems rolled out together (default 1: honest "
                   "per-problem times; more: throughput, each problem reports its batch's times)")  # fmt: skip
    g.add_argument("--max-steps", type=int, help="policies: rollout step cap (default 150)")
    g.add_argument("--device", default="cpu", help="policies: torch device")
    g.add_argument("--threads", type=int, help="policies: torch threads while planning")
    g.add_argument(
        "--compile",
        action="store_const",
        const=True,
        default=None,
        help="policies, hybrid: run the policy step's network and FK as compiled kernels (torch.compile; "
        "several times faster per step, seconds to build in each process: for many problems or a server)",
    )
    _add_clearance_options(g, "policy, hybrid: ")
    _add_homing_options(g, "policy, hybrid: ")
    s.add_argument("--seed", type=_seed, default=0, help="run seed; problem i is planned with a seed from (seed, i)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    from elmp.config_args import add_config_flags
    from elmp.policy.config import KINDS
    from elmp.training.config import AMP_MODES, TARGET_FORMS, APGConfig, APGLossWeights, BCConfig

    p = argparse.ArgumentParser(prog="elmp", description="Tool-aware neural motion planning for robot arms.")
    from elmp import __version__

    p.add_argument("--version", action="version", version=f"elmp {__version__}")
    sub = p.add_subparsers(dest="verb", required=True, metavar="VERB")

    s = sub.add_parser(
        "problems",
        help="sample a problem set",
        description="Sample planning problems of a "
        "scene family (tabletop, cubby, dresser, cabinet, bin, or mixed) and write a problem file.",
    )
    s.add_argument("--env", required=True)
    s.add_argument("--n", type=int, required=True, help="number of problems")
    s.add_argument("--seed", type=_seed, default=0)
    s.add_argument("--tool", default="random", help="random (default), none, or a tool name such as wrench-3")
    s.add_argument("--hard", action="store_true", help="targets with the tool/EE -3..10 cm from obstacles")
    s.add_argument("--robot", help="a robot of elmp robots or a robot description file (default panda)")
    s.add_argument("--out", required=True)
    s.set_defaults(func=cmd_problems)

    s = sub.add_parser("robots", help="the robots elmp knows",
                       description="List the robots that ship with elmp (a problem file's \"robot\", --robot NAME); "
                       "any other arm is a URDF plus a description file (--robot FILE.yaml).")  # fmt: skip
    s.add_argument("--seed", type=_seed, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_robots)

    s = sub.add_parser(
        "import-problems",
        help="convert external problem sets",
        description="Convert robometrics YAML or MoveIt scene+request YAML pairs to a problem file.",
    )
    s.add_argument("paths", nargs="+")
    s.add_argument("--format", required=True, choices=["robometrics", "moveit"])
    s.add_argument("--out", required=True)
    s.add_argument("--seed", type=_seed, default=0, help="unused; accepted for uniformity")
    s.add_argument(
        "--no-check",
        action="store_true",
        help="skip checking each start and goal (mesh checker; the planners' sphere model), recorded in "
        "extras.import_check",
    )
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
    s.add_argument("--robot", help="with --env: a robot of elmp robots or a description file (default panda; "
                   "with --problems: the file's robot)")  # fmt: skip
    s.add_argument("--tool", default="random")
    s.add_argument("--hard", action="store_true")
    s.add_argument("--out", required=True)
    s.add_argument("--planner", default="rrtconnect", help="rrtconnect (default), bitstar, aitstar")
    s.add_argument("--time-limit", type=float, default=2.0, help="planner budget per problem (s)")
    s.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    s.add_argument("--shard-size", type=int, default=64)
    s.add_argument("--backend", default="local", choices=["local", "ray"])
    s.add_argument("--seed", type=_seed, default=0)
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
    s.set_defaults(func=cmd_generate_data)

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
    s.add_argument("--seed", type=_seed, default=0, help="which problems, and which states of successes")
    s.add_argument("--out", required=True, help="the problem file to write")
    s.set_defaults(func=cmd_dagger_problems)

    s = sub.add_parser(
        "teacher-labels",
        help="states the network alone visits, labelled by the policy's step (teacher-student rounds)",
        description="Roll the network alone out on sampled training problems and label every state it visits with "
        "the configuration --planner policy (the same network with homing and the clearance projection) would step "
        "to from it. train-bc --labels regresses the network's step onto them. Written in chunks: rerun the same "
        "command to resume after a kill.",
    )
    s.add_argument("--checkpoint", help="the student (default: the shipped model)")
    s.add_argument("--env", nargs="+", default=["tabletop", "cubby", "dresser"], help="families, cycled")
    s.add_argument("--n", type=int, default=1024, help="problems to roll out on (default 1024)")
    s.add_argument("--seed", type=_seed, default=30000, help="problem seed (a training seed; default 30000)")
    s.add_argument("--chunk", type=int, default=64, help="problems per rollout batch and shard (default 64)")
    s.add_argument("--max-steps", type=int, help="rollout step cap (default: the protocol's)")
    s.add_argument("--threads", type=int, help="torch threads")
    s.add_argument("--force-new", action="store_true", help="discard shards of another run and start over")
    s.add_argument("--quiet", action="store_true")
    s.add_argument("--out", required=True, help="the labels file (HDF5) to write")
    s.set_defaults(func=cmd_teacher_labels)

    s = sub.add_parser(
        "merge-data",
        help="join expert files into one",
        description="Join expert HDF5 files (generate-data's) into one file, atomically; task numbers are "
        "renumbered so that they stay unique.",
    )
    s.add_argument("paths", nargs="+", help="expert files, in order")
    s.add_argument("--out", required=True)
    s.add_argument("--seed", type=_seed, default=0, help="unused (a merge is deterministic); accepted for uniformity")
    s.set_defaults(func=cmd_merge_data)

    s = sub.add_parser(
        "train-bc",
        help="behaviour-cloning pre-training",
        description="Train a policy network on expert trajectories (BC loss: action + FK-sphere term). Rerun the "
        "same command to resume from OUT; under torchrun it trains data-parallel.",
    )
    add_config_flags(s, BCConfig, BC_FLAGS, {"preset": TRAIN_PRESETS, "kind": KINDS, "amp": AMP_MODES})
    s.add_argument("--restart", action="store_true", help="ignore an existing OUT instead of resuming it")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_train_bc)

    s = sub.add_parser(
        "finetune",
        help="APG fine-tuning on sampled problems (no expert data)",
        description="Fine-tune a checkpoint with Analytical Policy Gradients: unroll the policy through the "
        "differentiable kinematics on freshly sampled problems and backpropagate target, collision and smoothness "
        "losses. Rerun the same command to resume from OUT; under torchrun it trains data-parallel.",
    )
    s.add_argument("--checkpoint", required=True, help="the policy to start from (BC or APG checkpoint)")
    s.add_argument("--env", nargs="+", help="scene families to sample problems from")
    add_config_flags(s, APGConfig, APG_FLAGS, {"preset": TRAIN_PRESETS, "amp": AMP_MODES})
    add_config_flags(s, APGLossWeights, APG_WEIGHT_FLAGS, {"target_form": TARGET_FORMS})
    ck = s.add_mutually_exclusive_group()
    ck.add_argument(
        "--no-activation-checkpointing",
        dest="activation_checkpointing",
        action="store_false",
        help="keep every step's activations (faster; with a PointNet++ kind several GB more memory)",
    )
    ck.add_argument(
        "--activation-checkpointing",
        dest="activation_checkpointing",
        action="store_true",
        help="recompute each step's activations in the backward pass (less memory, slower)",
    )
    s.set_defaults(activation_checkpointing=None)  # the network's own choice (local: off, PointNet++: on)
    s.add_argument("--restart", action="store_true", help="ignore an existing OUT instead of resuming it")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_finetune)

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
    _add_scale_options(s)
    s.add_argument("--out", required=True)
    s.add_argument("--index", type=int, help="which trajectory of a file with several (0-based)")
    s.add_argument("--rate", type=float, help="resample at this rate (Hz, e.g. 1000 for a 1 kHz controller): "
                   "points of the verified curve at fixed times, the first and last exactly the waypoints")  # fmt: skip
    s.add_argument("--seed", type=_seed, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_export)

    s = sub.add_parser(
        "depth-cloud",
        help="a depth image -> a point-cloud scene (.npy) in the robot base frame",
        description="Back-project a depth image with OpenCV pinhole intrinsics (x = (u - cx) z / fx, y = (v - cy) z "
        "/ fy, z forward) and the camera's pose in the robot base frame into an N x 3 .npy cloud for elmp plan "
        "--scene-cloud. Pixels with 0, negative or non-finite depth, or beyond --max-depth, give no point. The cloud "
        "must not contain the robot: crop it, or point the camera away from the arm.",
    )
    s.add_argument("depth", help="depth image: .npy (metres, unless --depth-scale) or 16-bit .png (millimetres)")
    s.add_argument("--fx", type=float, required=True)
    s.add_argument("--fy", type=float, required=True)
    s.add_argument("--cx", type=float, required=True)
    s.add_argument("--cy", type=float, required=True)
    s.add_argument("--camera-pose", type=float, nargs=7, metavar=("X", "Y", "Z", "QW", "QX", "QY", "QZ"),
                   help="the camera (OpenCV optical frame) in panda_link0 (default: identity)")  # fmt: skip
    s.add_argument("--depth-scale", type=float, help="metres per pixel unit (default: 1 for .npy, 0.001 for .png)")
    s.add_argument("--max-depth", type=float, default=float("inf"), help="drop returns beyond this (m)")
    s.add_argument("--voxel", type=float, default=0.0, help="keep one point per voxel of this edge (m); 0: all")
    s.add_argument("--float32", action="store_true", help="store float32 (half the file)")
    s.add_argument("--out", required=True, help="the .npy cloud to write")
    s.add_argument("--seed", type=_seed, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_depth_cloud)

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
    _add_cloud_options(s)
    s.add_argument("--seed", type=_seed, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_view)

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
        help="hybrid (default: the model proposes, verification selects, refinement and RRTConnect "
        "finish) or policy (the model alone, in closed loop)",
    )
    s.add_argument("--n-per-env", type=int, default=2, help="problems per scene family (default 2)")
    s.add_argument("--envs", nargs="+", help="scene families (default: all five)")
    s.add_argument("--html", default="elmp-demo.html", help="viewer page to write (default elmp-demo.html)")
    s.add_argument("--no-html", action="store_true", help="write no page")
    s.add_argument("--json", help="also write the metrics file")
    s.add_argument("--max-steps", type=int, default=150, help="rollout step cap (default 150)")
    s.add_argument("--threads", type=int, help="torch threads")
    s.add_argument("--seed", type=_seed, default=9900, help="first seed of the held-out demo problems (default 9900)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_demo)

    s = sub.add_parser(
        "ship",
        help="make a checkpoint the package's default model",
        description="Write an inference-only copy of a trained checkpoint (optimizer state dropped, training "
        "commands kept) as the package's default model (src/elmp/checkpoints/elmp-cpu.pt) or --out, and describe it.",
    )
    s.add_argument("--checkpoint", required=True, help="a trained checkpoint (stage bc or apg)")
    s.add_argument("--out", help="where to write (default: the package's default model)")
    s.add_argument("--note", help="a line recorded in the checkpoint's provenance")
    s.add_argument("--seed", type=_seed, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_ship)

    s = sub.add_parser(
        "transfer",
        help="APG vs BC fine-tuning on an unseen family against the number of problems",
        description="From a checkpoint pre-trained on other families: APG fine-tuning on sampled problems of ENV, "
        "snapshotted after each budget of problems, beside BC fine-tuning on expert trajectories of the same "
        "problems; every model evaluated on held-out ENV problems with the network alone and with --planner policy "
        "(continuous verifier), APG against BC paired. Writes OUT/curve.json and curve.png. Rerun the same "
        "command to resume.",
    )
    s.add_argument("--checkpoint", required=True, help="the pre-trained checkpoint")
    s.add_argument("--env", required=True, help="the unseen family (cabinet, bin)")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--budgets", type=int, nargs="+", default=[64, 128, 256, 512], help="numbers of problems")
    s.add_argument("--batch-size", type=int, default=16, help="APG problems per iteration (default 16)")
    s.add_argument("--horizon", type=int, default=69)
    s.add_argument("--apg-lr", type=float, default=1e-4)
    s.add_argument("--w-target", type=float, default=100.0, help="APG target-loss weight (default 100)")
    s.add_argument("--target-form", choices=["squared", "distance"], default="squared", help="APG target loss form")
    s.add_argument("--bc-lr", type=float, default=1e-4)
    s.add_argument("--bc-epochs", type=float, default=4.0, help="BC passes over each budget's trajectories")
    s.add_argument("--planner", default="rrtconnect", help="expert planner of the BC arm")
    s.add_argument("--time-limit", type=float, default=5.0, help="expert planner budget per problem (s)")
    s.add_argument("--workers", type=int, default=1, help="expert planning processes")
    s.add_argument("--eval-problems", help="held-out problem file (default: sampled at the benchmark set's seed)")
    s.add_argument("--n-eval", type=int, default=48, help="held-out problems (default 48)")
    s.add_argument("--eval-steps", type=int, default=150)
    s.add_argument("--planners", nargs="+", choices=["network", "policy"], default=["network", "policy"],
                   help="how each model is evaluated (default: both)")
    s.add_argument("--threads", type=int, help="torch threads")
    s.add_argument("--seed", type=_seed, default=0, help="unused: every stage has its own fixed seeds")
    s.add_argument("--quiet", action="store_true", help="no progress bars")
    s.set_defaults(func=cmd_transfer)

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
    _add_scale_options(s)
    _add_cloud_options(s)
    _add_planner_options(s)
    s.set_defaults(func=cmd_plan)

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
    _add_cloud_options(s)
    _add_planner_options(s)
    s.set_defaults(func=cmd_evaluate)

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
    s.add_argument("--seed", type=_seed, default=0, help="unused; accepted for uniformity")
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
    s.add_argument("--seed", type=_seed, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_compare)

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
    s.add_argument("--seed", type=_seed, default=9000, help="base seed B, 9000-9697 (default 9000)")
    s.add_argument("--sets", nargs="+", choices=["heldout", "hard", "cabinet", "bin"], help="only these sets")
    s.add_argument("--workers", type=int, default=1, help="sampling processes (the sets do not depend on it)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_benchmark_sets)

    s = sub.add_parser(
        "deploy",
        help="closed-loop deployment with simulated depth cameras",
        description="Run a policy in closed loop on each problem (the paper's deployment setup): two simulated "
        "depth cameras at 10 Hz (robot points filtered out), the policy at 30 Hz, a safety filter that holds "
        "position on non-finite, out-of-limit, too-fast or colliding commands, three waypoints per step to a "
        "simulated position controller; every executed waypoint is judged by the mesh checker against the true "
        "scene. With --moving, a 5 cm sphere sweeps across each problem's route. Prints success, collision and "
        "hold rates and per-stage latencies.",
    )
    s.add_argument("--checkpoint", required=True, help="policy checkpoint (.pt)")
    s.add_argument("--problems", required=True, help="a problem file (elmp.problems/1)")
    s.add_argument("--n", type=int, help="only the first N problems")
    s.add_argument("--moving", action="store_true", help="add a moving obstacle to every problem")
    s.add_argument("--speed", type=float, default=0.2, help="moving obstacle speed (m/s, default 0.2)")
    s.add_argument("--noise", type=float, default=0.002, help="depth noise std (m, default 0.002; 0: ideal cameras)")
    s.add_argument("--max-steps", type=int, default=150, help="policy steps per problem (default 150 = 5 s)")
    s.add_argument("--threads", type=int, default=1, help="torch / numba threads (default 1)")
    _add_clearance_options(s, "")
    _add_homing_options(s, "")
    s.add_argument("--no-rate-limit", dest="rate_limit", action="store_false", help="send the network's steps as "
                   "they are (the safety filter then holds those faster than the velocity limits allow at 30 Hz) "
                   "instead of scaling them down to the limits")  # fmt: skip
    s.add_argument("--json", help="write the summary and every run here")
    s.add_argument("--seed", type=_seed, default=0, help="run seed (sensor noise, resampling, obstacle paths)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_deploy)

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
        help="learned planners: the policy step as compiled kernels "
        "(torch.compile; built while the server warms up, several times faster per step)",
    )
    s.add_argument("--allow-remote", action="store_true", help="listen on a non-loopback address (no authentication)")
    s.add_argument("--robot", help="the robot the server plans for (default panda): requests for another are refused")
    s.add_argument("--seed", type=_seed, default=0, help="unused (each request has its own ?seed=)")
    s.set_defaults(func=cmd_serve)

    s = sub.add_parser(
        "robot",
        help="describe the robot model",
        description="Print the robot's frames, its fitted collision spheres and their coverage.",
    )
    s.add_argument("--robot", default="panda")
    s.add_argument("--seed", type=_seed, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_robot)
    return p


def printable(text) -> str:
    """``text`` with control characters (terminal escapes among them) and lone surrogates
    escaped, so that a name from a file can never drive the terminal it is printed on."""
    import unicodedata

    out = []
    for ch in str(text):
        o = ord(ch)
        if (
            ch in "\n\t"
            or (32 <= o < 127)
            or (o >= 160 and unicodedata.category(ch) not in ("Cc", "Cf", "Cs", "Co", "Cn"))
        ):
            out.append(ch)
        else:  # control, format (bidirectional overrides among them), surrogate, private, unassigned
            out.append(ch.encode("unicode_escape", "backslashreplace").decode("ascii"))
    return "".join(out)


def _input_paths(args) -> list[str]:
    """Existing files named by any argument that is not an output: what an output may not replace."""
    outputs = set(OUTPUT_FILES.get(args.verb, ()))
    found = []
    for key, value in vars(args).items():
        if key in outputs or key == "func":
            continue
        for v in value if isinstance(value, (list, tuple)) else [value]:
            if isinstance(v, str) and v and os.path.isfile(v):
                found.append(v)
    return found


def _check_outputs(args) -> None:
    inputs = _input_paths(args)
    for key in OUTPUT_FILES.get(args.verb, ()):
        path = getattr(args, key, None)
        if not path:
            continue
        flag = f"--{key.replace('_', '-')}"
        check_output_path(path, flag)
        for src in inputs:
            if os.path.exists(path) and os.path.samefile(path, src):
                raise InputError(f"{path} is an input of this command ({src}); write the output elsewhere", flag)


class _Terminated(Exception):
    """SIGTERM, raised in the main thread so that every ``finally`` and atomic writer cleans up."""


def _on_sigterm(signum, frame):  # pragma: no cover - exercised through a subprocess test
    raise _Terminated()


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> str:
    return printable(f"warning: {message}") + "\n"


def _robot_context(args):
    """The robot a verb works with, as the default robot while it runs: ``--robot`` where the
    verb has it, else the ``"robot"`` of its problem file (``--problems``) or expert file
    (``--data``), else the default robot (None)."""
    from elmp.robot.description import use_robot

    name = getattr(args, "robot", None)
    if name is None and isinstance(getattr(args, "problems", None), str) and os.path.isfile(args.problems):
        from elmp.files import read_json

        d = read_json(args.problems, "problem-set file")
        name = d.get("robot") if isinstance(d, dict) and isinstance(d.get("robot"), str) else None
    if name is None and isinstance(getattr(args, "data", None), str) and os.path.isfile(args.data):
        from elmp.training.bc import expert_robot  # (an expert file: dagger-problems)

        name = expert_robot(args.data)
    return use_robot(name)


def main(argv=None) -> int:
    import signal
    import warnings

    args = build_parser().parse_args(argv)
    verb = args.verb
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (a library caller): leave signals alone
        previous = None
    formatwarning, warnings.formatwarning = warnings.formatwarning, _one_line_warning  # one line, as errors are
    try:
        _check_outputs(args)
        with _robot_context(args):
            return args.func(args)
    except InputError as e:
        print(printable(f"elmp {verb}: error: {e}"), file=sys.stderr)
        return EXIT_INPUT
    except FileNotFoundError as e:
        what = f"{e.filename}: no such file" if e.filename else (str(e) or "no such file")
        print(printable(f"elmp {verb}: error: {what}"), file=sys.stderr)
        return EXIT_INPUT
    except (IsADirectoryError, NotADirectoryError, PermissionError) as e:
        print(printable(f"elmp {verb}: error: {e.filename}: {e.strerror.lower()}"), file=sys.stderr)
        return EXIT_INPUT
    except OSError as e:  # a file that is not what it claims (truncated HDF5, a foreign format), a full disk
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(printable(f"elmp {verb}: error: {msg}"), file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"elmp {verb}: interrupted; nothing half-written was left (rerun a resumable verb to resume)",
              file=sys.stderr)  # fmt: skip
        return 130
    except _Terminated:
        print(f"elmp {verb}: terminated; nothing half-written was left (rerun a resumable verb to resume)",
              file=sys.stderr)  # fmt: skip
        return 143
    except (RecursionError, OverflowError, UnicodeError, MemoryError) as e:  # input too deep, large or malformed
        what = {RecursionError: "nested too deeply", OverflowError: "a number out of range",
                MemoryError: "too large for memory"}.get(type(e), "not valid text")  # fmt: skip
        print(printable(f"elmp {verb}: error: the input is {what} ({type(e).__name__})"), file=sys.stderr)
        return EXIT_INPUT
    except Exception as e:
        if os.environ.get("ELMP_DEBUG"):
            raise
        msg = (str(e).splitlines() or [""])[0][:300]
        print(printable(f"elmp {verb}: internal error: {type(e).__name__}: {msg} (ELMP_DEBUG=1 shows the traceback; "
                        "please report it)"), file=sys.stderr)  # fmt: skip
        return 1
    finally:
        warnings.formatwarning = formatwarning
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
