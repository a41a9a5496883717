"""The classical baselines (trajectory optimiser, reactive MPC) and OMPL RRTConnect on held-out problems.

For each environment, N problems (seed >= 9000: the held-out range) with random tools; each
planner's trajectory is judged the same way as everything else: success = final TCP within
1 cm and 15° of the target AND every configuration free under the mesh checker
(:func:`elmp.robot.mesh_checker.mesh_checker`, robot + tool meshes, independent of the sphere
model) after 3× linear interpolation of the waypoints. Every planner first runs once on a
throwaway problem (numba / IK / OMPL warm-up). Printed per planner and environment:
success, the planners' own sphere-model verdict, env / self collisions and goal misses under the
judge, mean and median planning time, mean first-action time.

RRTConnect (:func:`elmp.planning.ompl.plan`) plans to the problem's ``goal_configuration``
(the sampler's IK solution; the baselines get only the target pose) and post-processes to 50
waypoints. OMPL crashes at interpreter exit, so the script ends with ``os._exit``. Run:

    python benchmarks/bench_baselines.py --n 10
    python benchmarks/bench_baselines.py --n 20 --planners optimizer mpc --json out.json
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
PLANNERS = ("optimizer", "mpc", "rrtconnect")


def interpolate3(q: np.ndarray) -> np.ndarray:
    """(T,7) -> (3(T−1)+1, 7): two linearly interpolated states inside every edge."""
    q = np.asarray(q, dtype=np.float64)
    if len(q) < 2:
        return q
    f = np.array([0.0, 1 / 3, 2 / 3])[None, :, None]
    inner = (q[:-1, None] + f * (q[1:, None] - q[:-1, None])).reshape(-1, q.shape[1])
    return np.concatenate([inner, q[-1:]])


def judge(problem, q, checker, model) -> dict:
    """Goal errors at the final configuration and mesh collisions along the 3×-interpolated path."""
    from elmp.robot.ik import tcp_pose_errors

    if q is None or len(q) == 0:
        none = {"reached": False, "env_collision": False, "self_collision": False, "success": False}
        return {**none, "pos": None, "rot": None}
    pos, rot = tcp_pose_errors(model, np.asarray(q)[-1:], problem.target.matrix)
    reports = checker.check_many(interpolate3(q), problem.scene, problem.tool, stop_at_first=True)
    env = any(r.env for r in reports)
    slf = any(r.self for r in reports)
    reached = bool(pos[0] < 0.01 and rot[0] < 15.0)
    return {
        "reached": reached,
        "env_collision": env,
        "self_collision": slf,
        "success": reached and not (env or slf),
        "pos": float(pos[0]),
        "rot": float(rot[0]),
    }


def run_planner(name: str, problem, seed: int) -> dict:
    """-> configurations, planning time, first-action time, the planner's own success flag and reason."""
    if name == "rrtconnect":
        from elmp.planning.ompl import PlannerConfig
        from elmp.planning.ompl import plan as ompl_plan

        t0 = time.perf_counter()
        res = ompl_plan(problem, PlannerConfig(planner="rrtconnect"), seed)
        t = time.perf_counter() - t0
        return {"q": res.trajectory, "time": t, "first": t, "own": res.success, "reason": res.reason}
    from elmp.planning.classical import baseline_plan

    tr = baseline_plan(name)(problem, seed=seed)
    return {
        "q": tr.configurations,
        "time": tr.planning_time_s,
        "first": tr.first_action_time_s,
        "own": bool(tr.extras["success"]),
        "reason": tr.extras["reason"],
    }


def summary(rows: list[dict]) -> dict:
    n = len(rows)
    times = np.array([r["time"] for r in rows])
    return {
        "n": n,
        "success": sum(r["success"] for r in rows) / n,
        "own_success": sum(r["own"] for r in rows) / n,
        "env_collision": sum(r["env_collision"] for r in rows) / n,
        "self_collision": sum(r["self_collision"] for r in rows) / n,
        "goal_missed": sum(not r["reached"] for r in rows) / n,
        "time_mean_s": float(times.mean()),
        "time_median_s": float(np.median(times)),
        "first_action_mean_s": float(np.mean([r["first"] for r in rows])),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="problems per environment")
    ap.add_argument("--seed", type=int, default=9000, help="problem-set seed (>= 9000: held out)")
    ap.add_argument("--envs", nargs="+", default=list(ENVS), choices=ENVS)
    ap.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS)
    ap.add_argument("--hard", action="store_true", help="hard problems (targets -3..10 cm from obstacles)")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--json", help="write per-problem rows and summaries here")
    args = ap.parse_args()
    if args.seed < 9000:
        print("warning: seeds below 9000 overlap the training / tuning ranges", file=sys.stderr)
    torch.set_num_threads(args.threads)

    from elmp.problems.sampling import ProblemSampler, sample_problem_at
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.robot.model import robot_model

    sampler = ProblemSampler()
    checker = mesh_checker()
    model = robot_model(torch.float64)
    rows = []
    warm = sample_problem_at(args.envs[0], args.seed + 1000, 0, sampler=sampler)
    for name in args.planners:  # compile / import / cache everything once, outside the timings
        run_planner(name, warm, seed=0)
    for env in args.envs:
        t0 = time.perf_counter()
        problems = [sample_problem_at(env, args.seed, i, hard=args.hard, sampler=sampler) for i in range(args.n)]
        print(f"# {env}: {args.n} problems sampled in {time.perf_counter() - t0:.1f} s", flush=True)
        for p in problems:
            for name in args.planners:
                out = run_planner(name, p, seed=0)
                j = judge(p, out["q"], checker, model)
                rows.append({"env": env, "problem": p.id, "planner": name, **{k: out[k] for k in out if k != "q"}, **j})
                print(
                    f"{p.id:24s} {name:10s} success={j['success']!s:5s} own={out['own']!s:5s} "
                    f"reason={out['reason']:22s} env={j['env_collision']!s:5s} self={j['self_collision']!s:5s} "
                    f"pos={j['pos'] if j['pos'] is None else round(j['pos'], 4)} "
                    f"rot={j['rot'] if j['rot'] is None else round(j['rot'], 1)} t={out['time']:.2f}s",
                    flush=True,
                )
    table = {}
    print()
    print(
        f"{'planner':10s} {'env':9s} {'n':>3s} {'success':>8s} {'own':>6s} {'envcol':>7s} {'selfcol':>7s} "
        f"{'miss':>6s} {'t_mean':>7s} {'t_med':>7s} {'first':>7s}"
    )
    for name in args.planners:
        for env in list(args.envs) + ["all"]:
            sel = [r for r in rows if r["planner"] == name and (env == "all" or r["env"] == env)]
            if not sel:
                continue
            s = summary(sel)
            table[f"{name}/{env}"] = s
            print(
                f"{name:10s} {env:9s} {s['n']:3d} {100 * s['success']:7.1f}% {100 * s['own_success']:5.1f}% "
                f"{100 * s['env_collision']:6.1f}% {100 * s['self_collision']:6.1f}% {100 * s['goal_missed']:5.1f}% "
                f"{s['time_mean_s']:6.2f}s {s['time_median_s']:6.2f}s {s['first_action_mean_s']:6.3f}s"
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "rows": rows, "summary": table}, f, indent=1)


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
