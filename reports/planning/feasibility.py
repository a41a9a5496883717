"""Which problems of a set can be solved at all: a target with no collision-free IK solution by the
mesh checker (the hard sets allow slight penetration of the target) cannot; list them beside the
statuses a planner's records give.

    python reports/planning/feasibility.py runs/sets/hard.json runs/planning/hybrid-hard.records.jsonl
"""

from __future__ import annotations

import json
import sys

import numpy as np


def main(problems_path: str, records_path: str) -> None:
    from elmp.planning.approach import mesh_valid_goals
    from elmp.problems.io import load_problems
    from elmp.robot.model import robot_model
    from elmp.verification.collision import check_configurations

    problems = {p.id: p for p in load_problems(problems_path).problems}
    recs = [json.loads(line) for line in open(records_path)]
    model = robot_model()
    infeasible, failed_feasible = [], []
    for r in recs:
        if r["success"]:
            continue
        p = problems[r["problem_id"]]
        ok = False
        if p.goal_configuration is not None:
            env, slf, _ = check_configurations(p, np.asarray(p.goal_configuration)[None])
            ok = not (env[0] or slf[0])
        if not ok:
            ok = len(mesh_valid_goals(p, model, n_goals=1)) > 0
        (failed_feasible if ok else infeasible).append(r["problem_id"])
    n = len(recs)
    solved = sum(r["success"] for r in recs)
    feasible = n - len(infeasible)
    print(f"{n} problems: {len(infeasible)} have no collision-free IK solution of the target (mesh checker); "
          f"solved {solved} of the {feasible} feasible ({100 * solved / feasible:.1f} %); "
          f"feasible but failed: {failed_feasible}")  # fmt: skip


if __name__ == "__main__":
    main(*sys.argv[1:3])
