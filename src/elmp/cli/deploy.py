"""Deployment: the closed loop with simulated cameras, a depth image as a scene cloud."""

from __future__ import annotations

import os
import time

from elmp.cli.common import check_count, load_eval_problems, progress_bar, seed_arg
from elmp.cli.options import add_clearance_options, add_homing_options, clearance_from_args, homing_from_args
from elmp.errors import InputError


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
        check_count(args.n)
    for flag, v in (("--speed", args.speed), ("--noise", args.noise)):
        if not v >= 0:
            raise InputError(f"must be >= 0, got {v}", flag)
    problems = load_eval_problems(args.problems)[: args.n]
    from elmp.policy.config import ClearanceConfig

    clearance = clearance_from_args(args) or ClearanceConfig()
    from elmp.policy.config import HomingConfig

    homing = homing_from_args(args) or HomingConfig()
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
        with progress_bar(len(problems), f"deploying ({name})") as bar:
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


def cmd_depth_cloud(args) -> int:
    import io

    import numpy as np

    from elmp.files import atomic_write
    from elmp.geometry.cloud import cloud_points, depth_to_cloud, read_depth_image, voxel_downsample
    from elmp.geometry.transforms import pose_to_matrix_np

    try:
        depth = read_depth_image(args.depth, args.depth_scale)
    except InputError as e:
        raise InputError(e.message, "--depth-scale") if e.field == "depth_scale" else e from None
    T = None
    if args.camera_pose is not None:
        from elmp.errors import as_unit_quaternion, as_vector

        p = as_vector(args.camera_pose[:3], 3, "--camera-pose")
        T = pose_to_matrix_np(p, as_unit_quaternion(args.camera_pose[3:], "--camera-pose"))
    pts = depth_to_cloud(depth, args.fx, args.fy, args.cx, args.cy, T,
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


def register(sub) -> None:
    """Add this group's verbs to the subparsers ``sub``."""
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
    add_clearance_options(s, "")
    add_homing_options(s, "")
    s.add_argument("--no-rate-limit", dest="rate_limit", action="store_false", help="send the network's steps as "
                   "they are (the safety filter then holds those faster than the velocity limits allow at 30 Hz) "
                   "instead of scaling them down to the limits")  # fmt: skip
    s.add_argument("--json", help="write the summary and every run here")
    s.add_argument("--seed", type=seed_arg, default=0, help="run seed (sensor noise, resampling, obstacle paths)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_deploy, outputs=("json",))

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
    s.add_argument("--seed", type=seed_arg, default=0, help="unused; accepted for uniformity")
    s.set_defaults(func=cmd_depth_cloud, outputs=("out",))
