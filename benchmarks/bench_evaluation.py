"""Evaluation throughput: problems/s of the checking + metrics stage alone, and end to end per planner.

The checking stage of ``elmp evaluate`` (:func:`elmp.evaluation.runner.record_for`) judges every
planned trajectory: 3x joint-space interpolation (50 waypoints -> 148 configurations), the
mesh-based check of every configuration (convex-hull links + exact tool primitives vs exact
obstacles, coal GJK/EPA; every contact recorded, no early exit), then goal errors, SPARC and
path lengths. This script times that stage on the same trajectories as the cheaper checkers, so
that each line prints its ratio against a baseline measured in the same run:

- ``sphere (numba)``: the planners' :class:`~elmp.robot.sphere_checker.SphereChecker` (zero margins)
  on the same interpolated configurations -- the **baseline** (ratio 1.00);
- ``sphere (torch)``: :class:`~elmp.robot.model.RobotModel` env + self distances, one batch per
  trajectory;
- ``mesh check``: :func:`elmp.verification.collision.check_trajectory` alone;
- ``metrics only``: goal errors, SPARC and path lengths without the collision check;
- ``check + metrics``: :func:`~elmp.evaluation.runner.record_for`, i.e. the whole checking stage;
- optionally (``--bullet``) pybullet's closest-point queries on the URDF meshes.

Trajectories: ``--trajectories FILE`` (e.g. written by ``elmp evaluate --trajectories``), else a
straight joint-space line from each problem's start to its goal configuration, 50 waypoints (the
protocol's length; straight lines hit obstacles more often than plans, so contacts are not rare).
End to end: ``--metrics FILE...`` prints the throughput recorded in metrics files of
``elmp evaluate`` next to this run's check-only rate; ``--plan NAME...`` evaluates planners live
on the first ``--n-plan`` problems (OMPL planners run in spawn workers, never in this process).
Timings are printed, never asserted. Run:

    python benchmarks/bench_evaluation.py                       # 4 sampled problems per env
    python benchmarks/bench_evaluation.py --problems runs/baselines/sets/heldout.json \\
        --trajectories runs/baselines/rrtconnect.trajectories.json --n 60 \\
        --metrics reports/baselines/*.json
    python benchmarks/bench_evaluation.py --plan rrtconnect optimizer --n-plan 3
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import torch

ENVS = ("tabletop", "cubby", "dresser")


def _problems(args):
    from elmp.problems.io import load_problems

    if args.problems:
        return list(load_problems(args.problems).problems)
    from elmp.problems.sampling import sample_problems

    # held-out-range seeds, a different one from the benchmark sets' (so nothing is reused)
    return [p for k, env in enumerate(ENVS) for p in sample_problems(env, args.per_env, seed=9500 + k)]


def _trajectories(args, problems):
    """-> (problems, trajectories) aligned by problem id; problems without a trajectory dropped."""
    from elmp.types import Trajectory
    from elmp.viz.scene_data import linear_path, load_trajectories

    if args.trajectories:
        by_id = {t.problem_id: t for t in load_trajectories(args.trajectories)}
        pairs = [(p, by_id[p.id]) for p in problems if p.id in by_id and by_id[p.id].extras.get("has_trajectory", True)]
        if not pairs:
            sys.exit(f"{args.trajectories}: no trajectory matches a problem of the problem file")
    else:
        pairs = [
            (p, Trajectory(p.id, linear_path(p.start, p.goal_configuration, 50), planner="straight line"))
            for p in problems
            if p.goal_configuration is not None
        ]
    if args.n and args.n < len(pairs):  # evenly spaced, so that every env of a set is represented
        pairs = [pairs[int(k)] for k in np.linspace(0, len(pairs) - 1, args.n).round()]
    return [p for p, _ in pairs], [t for _, t in pairs]


def _time(fn, items) -> tuple[float, list]:
    fn(*items[0])  # warm (numba compilation, torch kernels, lazily built tables)
    out = []
    t0 = time.perf_counter()
    for it in items:
        out.append(fn(*it))
    return time.perf_counter() - t0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", help="problem file (default: sample --per-env problems per env)")
    ap.add_argument("--per-env", type=int, default=4)
    ap.add_argument("--trajectories", help="trajectory file from elmp evaluate --trajectories")
    ap.add_argument("--n", type=int, default=0, help="at most this many trajectories, evenly spaced (0: all)")
    ap.add_argument("--bullet", action="store_true", help="also time pybullet (slow)")
    ap.add_argument("--metrics", nargs="*", default=[], help="metrics files of elmp evaluate (end-to-end rates)")
    ap.add_argument("--plan", nargs="*", default=[], help="planners to evaluate live, end to end")
    ap.add_argument("--n-plan", type=int, default=3, help="problems per live planner evaluation")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", help="also write the numbers here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from elmp.evaluation.runner import record_for
    from elmp.geometry.sdf import pack_scenes
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.robot.model import RobotModel, pack_tool_spheres
    from elmp.robot.sphere_checker import SphereChecker
    from elmp.verification.collision import check_trajectory, interpolate
    from elmp.verification.record import goal_errors, joint_path_length, smoothness, tcp_poses

    problems, trajs = _trajectories(args, _problems(args))
    checker = mesh_checker()  # built before any clock starts (~4 s: hulls and the pair list)
    model = RobotModel(checker.robot, torch.float64)
    qi = [interpolate(np.asarray(t.configurations)) for t in trajs]
    n, n_cfg = len(problems), sum(len(q) for q in qi)
    items = list(zip(problems, trajs, qi, strict=True))
    src = args.trajectories or "straight lines start -> goal configuration, 50 waypoints"
    print(f"{n} trajectories ({src}), {n_cfg} configurations after 3x interpolation ({n_cfg / n:.0f} per trajectory)")

    def numba(p, t, q):
        sc = SphereChecker(p.scene, p.tool, checker.robot, env_margin=0.0, self_margin=0.0)
        cl = np.array([sc.clearances(x) for x in q])
        return bool((cl[:, 0] <= 0).any()), bool((cl[:, 1] <= 0).any())

    def sphere_torch(p, t, q):
        with torch.no_grad():
            f = model.frames(torch.as_tensor(q))
            packed = pack_scenes([p.scene], torch.float64).index(torch.zeros(len(q), dtype=torch.long))
            ts = None if p.tool is None else pack_tool_spheres([p.tool], torch.float64).expand(len(q), -1, -1)
            e = model.env_distance(f, packed, ts).amin(1)
            s = model.self_distance(f, ts).amin(1)
        return bool((e <= 0).any()), bool((s <= 0).any())

    def mesh(p, t, q):
        c = check_trajectory(p, t.configurations, checker)
        return c.env, c.self

    def metrics_only(p, t, q):
        w = np.asarray(t.configurations)
        P = tcp_poses(w, checker.robot)
        goal_errors(P[-1], p.target)
        smoothness(w, t.dt, checker.robot)
        joint_path_length(w)
        return None

    def full(p, t, q):
        r = record_for(p, t, checker)
        return r.env_collision, r.self_collision

    stages = [
        ("sphere (numba), baseline", numba),
        ("sphere (torch, batched)", sphere_torch),
        ("mesh check", mesh),
        ("metrics only", metrics_only),
        ("check + metrics (evaluate)", full),
    ]
    if args.bullet:
        from elmp.verification.bullet import BulletWorld

        world = BulletWorld(checker.robot)

        def bullet(p, t, q):
            world.set_problem(p.scene, p.tool)
            de, ds = world.distances(q)
            return bool((de < 0).any()), bool((ds < 0).any())

        stages.insert(3, ("pybullet (URDF meshes)", bullet))
    results, verdicts = {}, {}
    for name, fn in stages:
        dt, out = _time(fn, items)
        results[name] = dt
        verdicts[name] = out
    base = results["sphere (numba), baseline"]
    head = f"{'stage':<30}{'problems/s':>12}{'ms/problem':>12}{'configs/s':>12}{'x baseline':>12}"
    print(head)
    print("-" * len(head))
    for name, dt in results.items():
        print(f"{name:<30}{n / dt:>12.2f}{1000 * dt / n:>12.1f}{n_cfg / dt:>12.0f}{base / dt:>12.3f}")
    mesh_v = verdicts["mesh check"]
    for name in ("sphere (numba), baseline", "sphere (torch, batched)") + (
        ("pybullet (URDF meshes)",) if args.bullet else ()
    ):
        agree = np.mean([(a[0] or a[1]) == (b[0] or b[1]) for a, b in zip(verdicts[name], mesh_v, strict=True)])
        print(f"  {name}: same collision verdict as the mesh checker on {100 * agree:.0f} % of the trajectories")
    n_col = sum(e or s for e, s in mesh_v)
    print(f"  mesh checker: {n_col}/{n} trajectories collide (every contact of every configuration is recorded)")
    check_rate = n / results["check + metrics (evaluate)"]
    doc = {
        "n": n,
        "configurations": n_cfg,
        "trajectories": src,
        "stages_s": results,
        "problems_per_s": {k: n / v for k, v in results.items()},
        "end_to_end": {},
    }

    if args.metrics:
        print(f"\nend to end, from metrics files (check-only rate measured above: {check_rate:.2f} problems/s)")
        head = (
            f"{'planner':<12}{'n':>5}{'plan s':>9}{'check s':>9}{'e2e /s':>9}{'plan /s':>9}{'check /s':>10}"
            f"{'e2e/check':>11}"
        )
        print(head)
        print("-" * len(head))
        for path in args.metrics:
            with open(path, encoding="utf-8") as f:
                m = json.load(f)
            tp = m.get("throughput") or {}
            if not tp.get("problems_per_s"):
                continue
            print(
                f"{m.get('planner', os.path.basename(path)):<12}{tp['n']:>5}{tp['plan_wall_s']:>9.0f}"
                f"{tp['check_wall_s']:>9.0f}{tp['problems_per_s']:>9.3f}{tp['planning_problems_per_s']:>9.3f}"
                f"{tp['checking_problems_per_s']:>10.2f}{tp['problems_per_s'] / check_rate:>11.3f}"
            )
            doc["end_to_end"][m.get("planner", path)] = tp

    if args.plan:
        from elmp.evaluation.runner import evaluate

        sub = problems[: args.n_plan]
        print(f"\nend to end, live on {len(sub)} problems (workers 1; the first problem pays each worker's warm-up)")
        for name in args.plan:
            ev = evaluate(sub, name, workers=1, checker=checker)
            tp = ev.timing
            print(
                f"{name:<12} {tp['problems_per_s']:.3f} problems/s end to end (planning "
                f"{tp['planning_problems_per_s']:.3f}/s, checking {tp['checking_problems_per_s']:.2f}/s); "
                f"{tp['problems_per_s'] / check_rate:.3f} x the check-only rate"
            )
            doc["end_to_end"][f"live:{name}"] = tp
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
