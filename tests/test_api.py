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


def test_a_plain_script_without_a_main_guard(tmp_path):
    """The README's example, as a user would run it: no ``if __name__ == "__main__":``; the
    classical planner's spawn workers used to re-run the script and die."""
    script = tmp_path / "plan_it.py"
    script.write_text(textwrap.dedent("""
        import elmp
        [problem] = elmp.sample_problems("tabletop", 1, seed=9000)
        traj = elmp.plan(problem, planner="rrtconnect")
        print("RESULT", traj.status.value, traj.extras["success"], len(traj.configurations))
    """))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.count("RESULT") == 1 and "RESULT ok True" in r.stdout
