"""The one-call API: elmp.plan / plan_many return verified trajectories, from a Problem or its
parts, and work from a plain script with no ``__main__`` guard (the workers do not re-run it)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import elmp
from elmp.errors import InputError


@pytest.fixture(scope="module")
def problem():
    return elmp.sample_problems("tabletop", 1, seed=9000)[0]


def test_plan_a_problem_and_its_parts(problem):
    t = elmp.plan(problem, planner="optimizer")
    assert t.extras["success"] and t.status is elmp.PlanStatus.OK and t.extras["verified_by"] == "mesh"
    parts = elmp.plan(scene=problem.scene, tool=problem.tool, start=problem.start, target=problem.target.matrix,
                      planner="optimizer")  # fmt: skip
    assert parts.status is elmp.PlanStatus.OK and np.allclose(parts.configurations[0], problem.start)
    with pytest.raises(InputError) as e:
        elmp.plan(start=problem.start, target=np.eye(3), planner="optimizer")
    assert e.value.field == "target"
    with pytest.raises(InputError) as e:
        elmp.plan(start=[9.0] * 7, target=problem.target, planner="optimizer")  # outside the joint limits
    assert "start" in e.value.field


def readme_example() -> str:
    """The README's Python example: the ```python block after ``<!-- example: api -->``."""
    from pathlib import Path

    text = (Path(__file__).parents[1] / "README.md").read_text()
    block = text.split("<!-- example: api -->", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    return textwrap.dedent(block)


def test_the_readme_example_runs_as_a_plain_script(tmp_path):
    """The README's example, as a user would run it: a plain script, no ``if __name__ ==
    "__main__":`` (the classical planners' spawn workers used to re-run such a script and die)."""
    script = tmp_path / "plan_it.py"
    script.write_text(
        readme_example()
        + textwrap.dedent("""
        assert traj.status is elmp.PlanStatus.OK, traj.extras["status"]
        print("RESULT", traj.status.value, len(traj.extras["time_from_start"]) == len(traj.configurations))
        fallback = elmp.plan(problem, planner="rrtconnect")  # spawn workers from a plain script
        print("RRT", fallback.status.value)
    """)
    )
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.count("RESULT") == 1 and "RESULT ok True" in r.stdout and "RRT ok" in r.stdout


def test_later_calls_reuse_the_built_planner(problem, tmp_path, monkeypatch):
    """elmp.plan builds a planner (model, checkers, workers) once per process and arguments; a
    checkpoint that changes on disk is loaded anew."""
    import shutil

    from elmp import api
    from elmp.checkpoints import shipped_path
    from elmp.planning import registry

    built, real = [], registry.get_planner

    def counting(*a, **k):
        built.append(a)
        return real(*a, **k)

    monkeypatch.setattr(registry, "get_planner", counting)
    api._PLANNERS.clear()
    ck = tmp_path / "m.pt"
    shutil.copy(shipped_path(), ck)
    a = elmp.plan(problem, planner="network", checkpoint=str(ck))
    b = elmp.plan(problem, planner="network", checkpoint=str(ck))
    assert len(built) == 1 and np.array_equal(a.configurations, b.configurations)
    elmp.plan(problem, planner="network", checkpoint=str(ck), max_steps=20)  # other options: another planner
    assert len(built) == 2
    import os

    os.utime(ck, ns=(os.stat(ck).st_atime_ns, os.stat(ck).st_mtime_ns + 10**9))  # the file changed
    elmp.plan(problem, planner="network", checkpoint=str(ck))
    assert len(built) == 3
