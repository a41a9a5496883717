"""DAgger relabelling (elmp.training.dagger) and joining expert files (merge_files, merge-data)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from elmp.data.dataset import ExpertDataset
from elmp.data.generate import merge_files, read_rows
from elmp.errors import InputError
from elmp.training.dagger import expert_problems, relabel_problems, visited_states
from elmp.types import Trajectory


def _traj(n, status, waypoint=None, has=True):
    ex = {"status": status, "verified_by": "mesh", "has_trajectory": has}  # (a verdict, as verify writes it)
    if waypoint is not None:
        ex["collision"] = {"waypoint": waypoint, "pair": ["tool[0]", "shelf"], "kind": "env"}
    Q = np.linspace(0.0, 0.3, n)[:, None] * np.ones((1, 7))
    return Trajectory("p", Q, extras=ex)


def test_visited_states_per_status():
    rng = np.random.default_rng(0)
    assert visited_states(_traj(40, "env_collision", 10), rng) == [5, 8]
    assert visited_states(_traj(40, "self_collision", 10), rng, back=(1, 3, 20)) == [7, 9]
    assert visited_states(_traj(40, "env_collision", 2), rng) == []  # nothing before it but the start
    assert visited_states(_traj(150, "not_reached"), rng) == [75, 149]
    assert visited_states(_traj(50, "ok"), rng, success_fraction=0.0) == []
    picks = [visited_states(_traj(50, "ok"), rng, success_fraction=1.0) for _ in range(50)]
    assert all(len(p) == 1 and 1 <= p[0] < 25 for p in picks)
    assert visited_states(_traj(50, "no_solution", has=False), rng) == []


def test_relabel_problems_keep_all_but_the_start(generated):
    out, _ = generated
    [p, p2] = expert_problems(str(out), 2, seed=0)
    assert p.goal_configuration is not None
    t = _traj(30, "env_collision", 12)
    Q = np.asarray(p.start)[None] + np.linspace(0, 0.05, 30)[:, None]
    t = Trajectory(p.id, Q, extras=t.extras)
    [a, b] = relabel_problems([p, p2], [t, _traj(30, "ok")], success_fraction=0.0)
    assert (a.id, b.id) == (f"{p.id}~w7", f"{p.id}~w10")
    np.testing.assert_allclose(a.start, Q[7])
    for q in (a, b):
        assert q.goal_configuration == p.goal_configuration
        assert q.target == p.target and q.scene == p.scene and q.tool == p.tool
    with pytest.raises(InputError, match="must be >= 1") as e:
        relabel_problems([p], [t], back=(0, 2))  # 0: the colliding state itself
    assert e.value.field == "back"
    no_goal = p.__class__(**{**p.__dict__, "goal_configuration": None})
    with pytest.raises(InputError, match="goal_configuration"):
        relabel_problems([no_goal], [t])


def test_expert_problems_draws_without_replacement(generated):
    out, summary = generated
    every = expert_problems(str(out), None)
    assert len(every) == summary.succeeded
    some = expert_problems(str(out), 3, seed=4)
    assert len({p.id for p in some}) == 3 and {p.id for p in some} <= {p.id for p in every}
    with pytest.raises(InputError, match="n"):
        expert_problems(str(out), 0)


def test_merge_files_renumbers_and_keeps_every_row(generated, tmp_path):
    out, _ = generated
    rows, rej, _ = read_rows(str(out))
    merged = tmp_path / "m.h5"
    n_ok, n_rej = merge_files([str(out), str(out)], str(merged))
    assert (n_ok, n_rej) == (2 * len(rows), 2 * len(rej))
    mrows, mrej, attrs = read_rows(str(merged))
    idx = [r["index"] for r in mrows] + [r["index"] for r in mrej]
    assert len(set(idx)) == len(idx)  # unique after renumbering
    for a, b in zip(mrows, rows + rows):
        np.testing.assert_array_equal(a["trajectory"], b["trajectory"])
        assert a["problem_json"] == b["problem_json"]
    assert attrs["source"] == "merged" and len(json.loads(attrs["config"])["merged"]) == 2
    ds = ExpertDataset(str(merged))
    assert ds.K == 2 * len(rows) and ds.problem(ds.K - 1).id == rows[-1]["problem_id"]


def test_merge_files_refuses_bad_inputs(generated, tmp_path):
    out, _ = generated
    with pytest.raises(InputError, match="at least two"):
        merge_files([str(out)], str(tmp_path / "m.h5"))
    with pytest.raises(InputError, match="one of the inputs"):
        merge_files([str(out), str(out)], str(out))
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    with pytest.raises(InputError, match="junk.h5"):
        merge_files([str(out), str(junk)], str(tmp_path / "m.h5"))
    with pytest.raises(InputError, match="not a file"):
        merge_files([str(out), str(tmp_path / "missing.h5")], str(tmp_path / "m.h5"))


def test_dagger_cli_end_to_end(generated, tmp_path):
    """dagger-problems rolls the shipped model out and writes problems generate-data can plan."""
    out, _ = generated
    vis = tmp_path / "visited.json"
    r = subprocess.run([sys.executable, "-m", "elmp", "dagger-problems", "--data", str(out), "--n", "4",
                        "--success-fraction", "1", "--out", str(vis)], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "rolled out 4 problems" in r.stdout
    from elmp.problems.io import load_problems

    ps = load_problems(str(vis))
    base = {p.id: p for p in expert_problems(str(out), None)}
    for p in ps:
        src = base[p.id.split("~w")[0]]
        assert p.goal_configuration == src.goal_configuration and p.target == src.target
    bad = subprocess.run([sys.executable, "-m", "elmp", "dagger-problems", "--data", str(out), "--back", "0",
                          "--out", str(vis)], capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "--back" in bad.stderr


def test_derived_ids_keep_their_seed_so_held_out_states_are_refused():
    from elmp.problems.seeds import check_training_ids, seed_of

    assert seed_of("cubby-9001-000004~w12") == 9001 and seed_of("cubby-100-000004~w3") == 100
    assert seed_of("cubby-9001-000004~w12~w3") == 9001  # a state of a state (a second DAgger round)
    assert seed_of("cubby-100-000004~x3") is None  # only the DAgger suffix
    check_training_ids(["cubby-100-000004~w3"])
    with pytest.raises(InputError, match="reserved evaluation seeds"):
        check_training_ids(["tabletop-100-000000", "cubby-9001-000004~w12"])
