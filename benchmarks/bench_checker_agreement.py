"""How often the evaluation's mesh checker agrees with the sphere model, the numba checker and pybullet.

Problems are sampled from tabletop, cubby and dresser with random tools (``--seed``; seeds >= 9000
are the held-out range, so nothing here overlaps training sets). In each problem half of the
states are uniform within the joint limits (many self collisions, some with the table / shelves)
and half are the problem's start or goal configuration plus N(0, σ²) noise with σ ~ U(0.05, 0.4)
rad (near-contact states among the obstacles). Every state is labelled by

- ``mesh``: the evaluation checker (convex-hull links + exact tool primitives, coal), the reference;
- ``sphere``: the torch sphere model (RobotModel env / self distances <= 0, float64);
- ``numba``: the expert planners' SphereChecker at zero margins (same spheres, numba);
- ``bullet``: pybullet with the Panda URDF (convex hulls of its meshes) and primitive obstacles,
  on the mesh checker's self-collision pair list;

and the script prints, for env and self collisions separately, the 2×2 table of each checker
against the mesh checker, agreement per family, and each checker's states per second. Run:

    python benchmarks/bench_checker_agreement.py [--n 10000] [--seed 9000] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def sample_states(problems, n_total: int, rng: np.random.Generator, robot) -> list[np.ndarray]:
    per = np.full(len(problems), n_total // len(problems))
    per[: n_total - per.sum()] += 1
    out = []
    for p, k in zip(problems, per):
        k_uni = k // 2
        uni = rng.uniform(robot.lower, robot.upper, (k_uni, robot.dof))
        anchors = np.array([p.start, p.goal_configuration if p.goal_configuration is not None else p.start])
        base = anchors[rng.integers(0, 2, k - k_uni)]
        sigma = rng.uniform(0.05, 0.4, (k - k_uni, 1))
        near = np.clip(base + sigma * rng.standard_normal((k - k_uni, robot.dof)), robot.lower, robot.upper)
        out.append(np.concatenate([uni, near]))
    return out


def table(rep, other: str, kind: str) -> str:
    c = rep.confusion(other, kind)
    return (
        f"  {kind:4s} {other:6s}  mesh free: {other} free {c.free_free:6d}  {other} hit {c.free_hit:6d}   |"
        f"  mesh hit: {other} free {c.hit_free:5d}  {other} hit {c.hit_hit:6d}   |"
        f"  agree {100 * c.agreement:6.2f} %  missed {100 * c.missed:5.2f} %  false alarm {100 * c.false_alarm:5.2f} %"
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="states in all (default 10000)")
    ap.add_argument("--seed", type=int, default=9000, help="problem and state seed (>= 9000: held-out range)")
    ap.add_argument("--problems-per-env", type=int, default=None, help="default: n / 300, at least 1")
    ap.add_argument("--envs", nargs="+", default=["tabletop", "cubby", "dresser"])
    ap.add_argument("--no-bullet", action="store_true")
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    args = ap.parse_args()
    if args.n < 1:
        ap.error("--n must be positive")
    if args.seed < 9000:
        print(f"note: seed {args.seed} is below the held-out range (>= 9000)")

    import torch

    from elmp.evaluation.agreement import agreement
    from elmp.problems.sampling import ProblemSampler, sample_problems
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.robot.model import RobotModel

    torch.set_num_threads(1)  # per-state comparisons; keep the machine's other users unharmed
    k = args.problems_per_env or max(1, args.n // 300)
    t0 = time.perf_counter()
    sampler = ProblemSampler()
    problems = [p for env in args.envs for p in sample_problems(env, k, seed=args.seed, sampler=sampler)]
    t_sample = time.perf_counter() - t0
    checker = mesh_checker()
    robot = checker.robot
    rng = np.random.default_rng([args.seed, 1])
    states = sample_states(problems, args.n, rng, robot)
    model = RobotModel(robot, torch.float64)
    # warm-up outside the timings: torch's first call, numba's JIT compilation
    agreement(problems[:1], [states[0][:2]], checker, model, bullet=False)

    t0 = time.perf_counter()
    rep = agreement(problems, states, checker, model, bullet=not args.no_bullet)
    t_all = time.perf_counter() - t0

    print(
        f"{rep.n} states in {len(problems)} problems ({k} per family: {', '.join(args.envs)}; random tools; "
        f"seed {args.seed}); sampling {t_sample:.1f} s, labelling {t_all:.1f} s"
    )
    print("collision fractions:")
    for name in rep.checkers:
        print(
            f"  {name:6s} env {100 * rep.env[name].mean():5.1f} %   self {100 * rep.self_[name].mean():5.1f} %   "
            f"any {100 * (rep.env[name] | rep.self_[name]).mean():5.1f} %"
        )
    print("against the mesh checker (missed = mesh collides, other says free; false alarm = the reverse):")
    others = [c for c in rep.checkers if c != "mesh"]
    for kind in ("env", "self"):
        for other in others:
            print(table(rep, other, kind))
    print("agreement with the mesh checker per family (env / self):")
    for env in args.envs:
        m = rep.family == env
        parts = [
            f"{o} {100 * rep.confusion(o, 'env', mask=m).agreement:6.2f} / "
            f"{100 * rep.confusion(o, 'self', mask=m).agreement:6.2f} %"
            for o in others
        ]
        print(f"  {env:9s} ({m.sum():5d} states)  " + "   ".join(parts))
    if rep.bullet_env is not None:
        for kind, lab, dist in (("env", rep.env, rep.bullet_env), ("self", rep.self_, rep.bullet_self)):
            dis = lab["mesh"] != lab["bullet"]
            near = dis & (np.abs(dist) < 0.002)
            print(
                f"  mesh vs bullet {kind} disagreements: {dis.sum()}, of which {near.sum()} within 2 mm of "
                "contact in pybullet"
            )
    print("throughput (queries only; scene set-up and compilation excluded):")
    for name in rep.checkers:
        print(f"  {name:6s} {rep.states_per_second(name):10.0f} states/s")
    if args.json:
        out = {
            "n": rep.n,
            "seed": args.seed,
            "problems": len(problems),
            "fractions": {
                n: {"env": float(rep.env[n].mean()), "self": float(rep.self_[n].mean())} for n in rep.checkers
            },
            "confusion": {o: {k: rep.confusion(o, k).to_dict() for k in ("env", "self")} for o in others},
            "states_per_second": {n: rep.states_per_second(n) for n in rep.checkers},
        }
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
