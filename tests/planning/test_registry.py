"""A new planner is its class plus one registry entry: the CLI, the evaluation and the API find it."""

import numpy as np

from elmp.planning import registry
from elmp.planning.base import Planner
from elmp.types import Trajectory


class _Straight(Planner):
    """A toy planner: the straight joint-space line to the goal configuration."""

    name = "straight"

    def __init__(self, steps: int = 20):
        self.steps = steps

    def config(self) -> dict:
        return {"steps": self.steps}

    def plan_many(self, problems, seed=0, workers=None, progress=None, indices=None):
        out = []
        for p in problems:
            q = np.linspace(p.start, p.goal_configuration, self.steps)
            out.append(Trajectory(p.id, q, planner=self.name, planning_time_s=0.0, first_action_time_s=0.0,
                                  extras={"success": True, "reason": "ok", "has_trajectory": True}))  # fmt: skip
        return out


def test_a_registered_planner_runs_through_the_cli(monkeypatch, tmp_path):
    import json

    from elmp.cli import main
    from elmp.problems.io import ProblemSet, save_problems
    from elmp.problems.sampling import sample_problems

    entry = registry.PlannerEntry("straight", lambda **kw: _Straight(**kw), ("time_limit",), False, "a line")
    monkeypatch.setitem(registry.REGISTRY, "straight", entry)
    problems = [p for p in sample_problems("tabletop", 4, seed=9000) if p.goal_configuration is not None][:1]
    save_problems(ProblemSet(problems), str(tmp_path / "p.json"))
    code = main(["evaluate", "--planner", "straight", "--problems", str(tmp_path / "p.json"), "--json",
                 str(tmp_path / "m.json"), "--quiet"])  # fmt: skip
    assert code in (0, 3)  # (3: the line collides; either way the verifier, not the planner, decided)
    doc = json.loads((tmp_path / "m.json").read_text())
    assert doc["planner"] == "straight" and doc["n"] == 1
    assert (
        main(
            [
                "evaluate",
                "--planner",
                "straight",
                "--workers",
                "2",
                "--problems",
                str(tmp_path / "p.json"),
                "--json",
                str(tmp_path / "m2.json"),
                "--quiet",
            ]
        )
        == 2
    )  # an option it does not take: refused
