"""plan / evaluate end to end: classical planners and a (fresh) policy, the metrics schema, trajectory
files that round-trip, RRTConnect through its spawn workers, honest timings, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from elmp.cli import main
from elmp.errors import InputError
from elmp.evaluation.metrics import METRIC_KEYS, RATE_KEYS, aggregate
from elmp.evaluation.runner import evaluate, read_records, record_for
from elmp.planning.base import Planner, task_seed
from elmp.planning.classical import OMPLPlanner
from elmp.planning.policy import PolicyPlanner
from elmp.planning.registry import PLANNER_NAMES, get_planner
from elmp.policy.checkpoint import fresh_checkpoint, save_checkpoint
from elmp.policy.config import NetworkConfig, PointNetOptions, SAConfig
from elmp.policy.presets import ObservationPreset
from elmp.problems.io import load_problems, save_problems
from elmp.viz.scene_data import load_trajectories

TINY_OBS = ObservationPreset(n_robot=64, n_tool=16, n_scene=64, n_target=16)
TINY_NET = NetworkConfig(
    options=PointNetOptions(SAConfig(16, 0.1, 8, (16, 16)), SAConfig(8, 0.3, 8, (16, 32)), (32, 32)),
    q_encoder=(16,), pose_encoder=(16,), tool_encoder=(8,), decoder=(32, 32),
)  # fmt: skip
N_PROBLEMS = 2


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Two sampled held-out tabletop problems (easy for the optimiser) and a fresh tiny checkpoint."""
    from elmp.problems.sampling import sample_problems

    d = tmp_path_factory.mktemp("eval")
    problems = sample_problems("tabletop", N_PROBLEMS, seed=9000)
    save_problems(problems, str(d / "p.json"))
    save_checkpoint(str(d / "tiny.pt"), fresh_checkpoint(TINY_NET, TINY_OBS, seed=1))
    return d


def check_metrics_schema(doc: dict, n: int, envs: set[str]):
    for group in [doc] + list(doc["by_env"].values()):
        assert set(METRIC_KEYS) <= set(group)
        for k in RATE_KEYS:
            assert group[k] is None or 0.0 <= group[k] <= 1.0, k
        for k in ("solution_time_s", "cold_start_time_s"):
            assert group[k] is None or group[k] >= 0.0
    assert doc["n"] == n and set(doc["by_env"]) == envs
    assert sum(g["n"] for g in doc["by_env"].values()) == n
    assert doc["format"] == "elmp.metrics/1" and doc["heldout_fraction"] == 1.0 and doc["n_training_seed_problems"] == 0
    tp = doc["throughput"]
    assert (
        tp["n"] == n
        and tp["problems_per_s"] > 0
        and tp["wall_s"] == pytest.approx(tp["plan_wall_s"] + tp["check_wall_s"])
    )


def test_optimizer_plan_and_evaluate(files, capsys):
    d = files
    ev_out, rec_out, tr_out, one = d / "opt.json", d / "opt.jsonl", d / "opt-traj.json", d / "opt-1.json"
    argv = ["--problems", str(d / "p.json"), "--planner", "optimizer", "--quiet", "--seed", "3"]
    outputs = ["--json", str(ev_out), "--records", str(rec_out), "--trajectories", str(tr_out)]
    assert main(["evaluate", *argv, *outputs]) == 0
    out = capsys.readouterr().out
    assert "tabletop" in out and "problems/s" in out
    doc = json.loads(ev_out.read_text())
    check_metrics_schema(doc, N_PROBLEMS, {"tabletop"})
    assert doc["planner"] == "optimizer" and doc["planner_kind"] == "global" and doc["seed"] == 3
    assert doc["success_rate"] == 1.0 and doc["planner_reasons"] == {"ok": N_PROBLEMS}
    assert doc["by_hardness"]["standard"]["n"] == N_PROBLEMS and "hard" not in doc["by_hardness"]
    # a global planner acts when it is done: cold start = solution time
    assert doc["cold_start_time_s"] == pytest.approx(doc["solution_time_s"])

    # the records re-aggregate to the same metrics; the trajectory file holds what they came from
    records = read_records(str(rec_out))
    assert [r.problem_id for r in records] == [p.id for p in load_problems(d / "p.json")]
    again = aggregate(records)
    assert {k: again[k] for k in METRIC_KEYS} == {k: doc[k] for k in METRIC_KEYS}
    trajs = load_trajectories(str(tr_out))
    problems = load_problems(d / "p.json").problems
    for p, tr, rec in zip(problems, trajs, records):
        assert tr.planner == "optimizer" and tr.extras["success"] and tr.extras["has_trajectory"]
        assert record_for(p, tr) == rec

    # `plan --index 1` plans problem 1 exactly as evaluate did (same seed), one JSON object
    assert main(["plan", *argv, "--index", "1", "--out", str(one)]) == 0
    obj = json.loads(one.read_text())
    assert isinstance(obj, dict) and obj["format"] == "elmp.trajectory/1" and obj["problem_id"] == problems[1].id
    assert obj["seed"] == task_seed(3, 1) == trajs[1].extras["seed"]
    np.testing.assert_allclose(load_trajectories(str(one))[0].configurations, trajs[1].configurations)


def test_policy_plan_and_evaluate(files, capsys):
    d = files
    ck, out, m = str(d / "tiny.pt"), d / "pol.json", d / "pol-metrics.json"
    argv = ["--problems", str(d / "p.json"), "--planner", "policy", "--checkpoint", ck, "--max-steps", "8", "--quiet",
            "--threads", "1"]  # fmt: skip
    assert main(["plan", *argv, "--out", str(out)]) == 3  # written; an untrained policy reaches nothing in 8 steps
    docs = json.loads(out.read_text())
    assert isinstance(docs, list) and len(docs) == N_PROBLEMS
    trajs = load_trajectories(str(out))
    for t, raw in zip(trajs, docs):
        assert raw["success"] is False and raw["status"] in ("not_reached", "env_collision", "self_collision")
        assert raw["verified_by"] == "mesh" and raw["planner_success"] is False and raw["planner_reason"] == "step_cap"
        assert t.planner == "elmp-init+clearance" and t.dt == 0.08  # the projection is on by default
        assert len(t.configurations) == t.extras["steps"] + 1 <= 9
        np.testing.assert_array_equal(t.configurations, np.asarray(raw["configurations"]))
        # per problem: query → first action (observation included) is part of the rollout
        assert 0 < t.first_action_time_s < t.planning_time_s
        assert t.extras["batch_size"] == 1
    assert main(["evaluate", *argv, "--json", str(m)]) == 3
    doc = json.loads(m.read_text())
    check_metrics_schema(doc, N_PROBLEMS, {"tabletop"})
    assert doc["planner_kind"] == "reactive" and doc["n_with_trajectory"] == N_PROBLEMS  # always scored
    assert doc["planner_config"]["checkpoint"] == ck and doc["planner_config"]["batch_size"] == 1
    assert "elmp-init" in capsys.readouterr().out


def test_policy_with_the_clearance_projection(files, capsys):
    """--clearance-* flags: the planner is named for it, its configuration is in the metrics, and
    the network-alone run (0 iterations) is the plain policy's."""
    d = files
    base = ["evaluate", "--problems", str(d / "p.json"), "--planner", "policy", "--checkpoint", str(d / "tiny.pt"),
            "--max-steps", "6", "--quiet", "--threads", "1"]  # fmt: skip
    runs = {}
    for label, extra in (
        ("plain", []),
        ("off", ["--clearance-iterations", "0"]),
        ("on", ["--clearance-margin", "0.5", "--clearance-step", "2", "--clearance-taper", "0.1"]),
    ):
        m = d / f"clear-{label}.json"
        assert main([*base, *extra, "--json", str(m), "--records", str(d / f"clear-{label}.jsonl")]) == 3
        runs[label] = (json.loads(m.read_text()), [json.loads(x) for x in (d / f"clear-{label}.jsonl").open()])
    on = runs["on"][0]["planner_config"]
    assert on["name"] == "elmp-init+clearance"
    assert on["clearance"] == {
        "margin": 0.5,
        "iterations": 6,
        "step": 2.0,
        "taper": 0.1,
        "cloud_points": 16384,
        "max_correction": 0.02,
    }
    off = runs["off"][0]["planner_config"]
    assert off["clearance"] is None and off["name"] == "elmp-init"
    key = ("problem_id", "position_error_m", "n_waypoints")
    assert [[r[k] for k in key] for r in runs["off"][1]] == [[r[k] for k in key] for r in runs["plain"][1]]
    assert [[r[k] for k in key] for r in runs["on"][1]] != [[r[k] for k in key] for r in runs["plain"][1]]
    # bad values and the wrong planner name the flag
    classical = ["evaluate", "--problems", str(d / "p.json"), "--planner", "rrtconnect", "--clearance-iterations", "2"]
    for argv, flag in (
        ([*base, "--clearance-step", "-1"], "--clearance-step"),
        (classical, "--clearance-iterations"),
        ([*base, "--homing-radius", "nan"], "--homing-radius"),
    ):
        assert main([*argv, "--json", str(d / "x.json")]) == 2
        assert flag in capsys.readouterr().err


def test_policy_batched_rollout_matches_one_at_a_time(files):
    problems = load_problems(files / "p.json").problems
    ck = fresh_checkpoint(TINY_NET, TINY_OBS, seed=1)
    before = torch.get_num_threads()
    planner = PolicyPlanner(ck, max_steps=4, threads=1)
    single = planner.plan_many(problems, seed=5)
    assert torch.get_num_threads() == before  # the planner's thread setting is restored
    planner.batch_size = N_PROBLEMS  # (one planner: building the robot's surface points takes seconds)
    batched = planner.plan_many(problems, seed=5)
    for a, b in zip(single, batched):
        assert a.extras["seed"] == b.extras["seed"]  # the same observation samples either way
        np.testing.assert_allclose(a.configurations, b.configurations, atol=1e-4)
        assert b.extras["batch_size"] == N_PROBLEMS
    assert batched[0].planning_time_s == batched[1].planning_time_s  # the batch's time, honestly


def test_rrtconnect_through_spawn_workers(files):
    """One worker, three problems: the sampled one (to its goal configuration), the same without a
    goal configuration (the planner picks the nearest collision-free IK solution), and the same with
    a goal outside the joint limits (the planner reports failure: a run without a trajectory)."""
    from elmp.types import Problem

    p = load_problems(files / "p.json").problems[0]
    d = p.to_dict()
    del d["goal_configuration"]
    problems = [p, Problem.from_dict({**d, "id": "no-goal"})]
    bad = Problem.from_dict({**d, "id": "bad-goal", "goal_configuration": [9.0] * 7})
    planner = get_planner("rrtconnect")
    assert isinstance(planner, OMPLPlanner) and planner.cfg.time_limit == 5.0
    records, trajs = evaluate(problems + [bad], planner, seed=0)
    assert [t.extras["goal_source"] for t in trajs] == ["problem", "ik", "problem"]
    t, r = trajs.pop(), records.pop()
    assert not t.extras["success"] and not t.extras["has_trajectory"] and t.extras["planner_reason"] == "goal_invalid"
    assert t.extras["status"] == "goal_invalid"
    assert t.configurations.shape == (1, 7) and not r.has_trajectory and not r.success
    for prob, t, r in zip(problems, trajs, records):
        assert t.extras["success"] and t.extras["status"] == "ok" and t.extras["ompl_planner"] == "rrtconnect", t.extras
        assert t.configurations.shape == (50, 7)
        np.testing.assert_allclose(t.configurations[0], prob.start, atol=1e-6)
        assert r.has_trajectory and r.solution_time_s == t.planning_time_s == t.first_action_time_s > 0
        assert r.position_error_m < 0.01 and not r.env_collision and not r.self_collision
    assert "ompl" not in __import__("sys").modules  # never imported in this process


def test_get_planner_names_and_errors(files):
    from elmp.errors import InputError

    assert set(PLANNER_NAMES) >= {"rrtconnect", "aitstar", "optimizer", "mpc"}
    assert get_planner("mpc").kind == "reactive" and get_planner("optimizer").kind == "global"
    assert get_planner("aitstar").config()["time_limit"] == 5.0
    with pytest.raises(InputError, match="checkpoint .*missing.pt does not exist"):  # a .pt name is a checkpoint
        get_planner(str(files / "missing.pt"))
    with pytest.raises(InputError, match="planner"):
        get_planner("rrtstar")
    with pytest.raises(InputError, match="takes no checkpoint"):
        get_planner("mpc", checkpoint=str(files / "tiny.pt"))
    assert get_planner().name == "hybrid" and get_planner().kind == "global"  # the default, on the shipped model
    assert get_planner(checkpoint=str(files / "tiny.pt")).name == "elmp-init+clearance"  # a checkpoint: the policy
    assert set(PLANNER_NAMES) >= {"hybrid", "policy"} and get_planner("policy").kind == "reactive"
    with pytest.raises(InputError, match="workers"):
        get_planner("rrtconnect", workers=0)
    with pytest.raises(InputError, match="time_limit"):
        get_planner("mpc", time_limit=3.0)


@pytest.mark.parametrize(
    "verb, extra, field",
    [
        ("evaluate", ["--planner", "rrtstar"], "--planner"),
        ("plan", ["--planner", "rrtstar"], "--planner"),
        ("evaluate", ["--planner", "optimizer", "--checkpoint", "CK"], "--checkpoint"),
        ("plan", ["--planner", "hybrid", "--batch-size", "2"], "--batch-size"),
        ("plan", ["--planner", "optimizer", "--index", "7"], "--index"),
        ("plan", ["--planner", "optimizer", "--index", "-1"], "--index"),
        ("evaluate", ["--checkpoint", "missing.pt"], "--checkpoint"),
        ("evaluate", ["--planner", "optimizer", "--batch-size", "4"], "--batch-size"),
        ("evaluate", ["--planner", "mpc", "--time-limit", "2"], "--time-limit"),
        ("evaluate", ["--planner", "rrtconnect", "--workers", "0"], "--workers"),
    ],
)
def test_bad_input_exits_2_naming_the_field(files, tmp_path, capsys, verb, extra, field):
    extra = [str(files / "tiny.pt") if a == "CK" else a for a in extra]
    out = tmp_path / "o.json"
    flag = "--json" if verb == "evaluate" else "--out"
    assert main([verb, "--problems", str(files / "p.json"), *extra, flag, str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert field in err and err.count("\n") == 1, err
    assert not out.exists()


def test_missing_problem_file_exits_2(tmp_path, capsys):
    out = tmp_path / "m.json"
    assert main(["evaluate", "--problems", str(tmp_path / "nope.json"), "--planner", "mpc", "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--problems" in err and "nope.json" in err and err.count("\n") == 1


def test_help_of_every_new_verb(capsys):
    for verb in ("plan", "evaluate", "report", "benchmark-sets"):
        with pytest.raises(SystemExit) as e:
            main([verb, "--help"])
        assert e.value.code == 0
        assert "--seed" in capsys.readouterr().out


class _StraightLine(Planner):
    """A planner stub: the straight joint-space line to each goal configuration (no search)."""

    name, kind = "straight", "global"

    def config(self) -> dict:
        return {}

    def plan_many(self, problems, seed=0, workers=None, progress=None, indices=None):
        from elmp.types import Trajectory
        from elmp.viz.scene_data import linear_path

        return [
            Trajectory(p.id, linear_path(p.start, p.goal_configuration, 50), planner=self.name, planning_time_s=0.0)
            for p in problems
        ]


def test_checking_stage_runs_with_one_torch_thread_and_restores(files, checker, monkeypatch):
    """The checking stage runs with ``check_threads`` torch threads (2 threads on a loaded 2-core
    machine made its small tensors ~8x slower); the caller's setting is restored afterwards."""
    from elmp.robot.swept import SweptChecker

    seen = []
    original = SweptChecker.check

    def spy(self, *a, **k):
        seen.append(torch.get_num_threads())
        return original(self, *a, **k)

    monkeypatch.setattr(SweptChecker, "check", spy)
    problems = load_problems(files / "p.json").problems
    old = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        ev = evaluate(problems, _StraightLine(), checker=checker)
        assert seen and set(seen) == {1} and torch.get_num_threads() == 2
        assert [r.problem_id for r in ev.records] == [p.id for p in problems]
        assert len(seen) >= len(problems) + 1  # one untimed warm-up record; two curves per free path
        seen.clear()
        evaluate(problems, _StraightLine(), checker=checker, check_threads=None)
        assert set(seen) == {2}
    finally:
        torch.set_num_threads(old)
    direct = [record_for(p, t, checker) for p, t in zip(problems, _StraightLine().plan_many(problems))]
    assert [r.to_dict() for r in ev.records] == [r.to_dict() for r in direct]


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "1"])
def test_bad_check_threads(files, bad):
    from elmp.errors import InputError

    with pytest.raises(InputError) as e:
        evaluate(load_problems(files / "p.json").problems, _StraightLine(), check_threads=bad)
    assert e.value.field == "check_threads"


def test_subset_document_rescores_some_problems_from_the_records():
    from elmp.errors import InputError
    from elmp.evaluation.metrics import aggregate
    from elmp.evaluation.runner import subset_document
    from elmp.verification.record import TrajectoryRecord

    recs = [
        TrajectoryRecord(
            f"{env}-9000-{i:06d}",
            env,
            hard=i % 2 == 1,
            success=i < 2,
            env_collision=i == 3,
            position_error_m=0.005,
            orientation_error_deg=3.0,
            n_waypoints=10,
        )  # fmt: skip
        for env in ("tabletop", "cubby")
        for i in range(4)
    ]
    full = {"planner": "elmp-apg", "planner_kind": "neural", "planner_config": {"step": 7}, "seed": 3,
            "problems": "all.json", "throughput": {"n": 8}}  # fmt: skip
    ids = ["cubby-9000-000003", "tabletop-9000-000000", "tabletop-9000-000001", "tabletop-9000-000000"]
    doc = subset_document(full, recs, ids, "half.json", source="m.json")
    sub = [recs[0], recs[1], recs[7]]
    assert doc["n"] == 3 and doc["success_rate"] == aggregate(sub)["success_rate"] == 2 / 3
    assert doc["by_env"]["cubby"]["env_collision_rate"] == 1.0
    assert doc["by_hardness"]["standard"]["n"] == 1 and doc["by_hardness"]["hard"]["n"] == 2
    assert doc["planner_config"] == {"step": 7} and doc["problems"] == "half.json" and doc["rescored_from"] == "m.json"
    assert "throughput" not in doc  # per-batch timing does not survive re-scoring
    with pytest.raises(InputError, match="no record"):
        subset_document(full, recs, ["dresser-9000-000000"])


# ----------------------------------------------------------------------------- resumable evaluation
def _outcome(ev):
    return [(r.problem_id, r.success, r.env_collision, round(r.position_error_m or 0, 9)) for r in ev.records]


def test_a_resumed_evaluation_equals_an_uninterrupted_one(files, tmp_path):
    """Chunks of one problem, the journal cut after the first entry (and a torn half line after
    it): the rerun plans only the second problem, and every record is the uninterrupted run's."""
    from elmp.evaluation.runner import evaluate, evaluate_resumable

    problems = load_problems(str(files / "p.json")).problems
    planner = get_planner("policy", checkpoint=str(files / "tiny.pt"), max_steps=8, threads=1)
    ref = evaluate(problems, planner, seed=3)
    journal = tmp_path / "m.json.partial.jsonl"
    full = evaluate_resumable(problems, planner, str(journal), seed=3, chunk=1)
    assert _outcome(full) == _outcome(ref) and full.timing["resumed"] == 0
    lines = journal.read_bytes().split(b"\n")
    assert len(lines) == 4 and lines[-1] == b""  # header + 2 entries
    journal.write_bytes(b"\n".join(lines[:2]) + b"\n" + lines[2][: len(lines[2]) // 2])  # killed mid-write
    calls = []
    orig = planner.plan_many

    def spy(ps, **kw):
        calls.append([p.id for p in ps])
        return orig(ps, **kw)

    planner.plan_many = spy
    resumed = evaluate_resumable(problems, planner, str(journal), seed=3, chunk=1)
    assert calls == [[problems[1].id]] and resumed.timing["resumed"] == 1
    assert _outcome(resumed) == _outcome(ref)
    assert [t.extras["status"] for t in resumed.trajectories] == [t.extras["status"] for t in ref.trajectories]


def test_a_journal_of_another_evaluation_is_refused(files, tmp_path):
    from elmp.evaluation.runner import evaluate_resumable

    problems = load_problems(str(files / "p.json")).problems
    planner = get_planner("policy", checkpoint=str(files / "tiny.pt"), max_steps=4, threads=1)
    journal = tmp_path / "j.jsonl"
    evaluate_resumable(problems[:1], planner, str(journal), seed=0)
    with pytest.raises(InputError, match="another planner, configuration, seed or problem set") as e:
        evaluate_resumable(problems[:1], planner, str(journal), seed=1)
    assert str(journal) in str(e.value)
    ev = evaluate_resumable(problems[:1], planner, str(journal), seed=1, restart=True)  # --restart
    assert ev.timing["resumed"] == 0
    with pytest.raises(InputError, match="integer >= 1"):  # checked before any file is touched
        evaluate_resumable(problems[:1], planner, str(tmp_path / "none.jsonl"), chunk=0)
    assert not (tmp_path / "none.jsonl").exists()


def test_evaluate_killed_then_rerun_resumes_and_cleans_up(files, tmp_path):
    """kill -9 an `elmp evaluate` once its journal holds an entry; the same command again plans
    only the rest, writes every output, and removes the journal."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from elmp.problems.sampling import sample_problems

    save_problems(sample_problems("tabletop", 6, seed=9003), str(tmp_path / "p6.json"))
    m = tmp_path / "m.json"
    cmd = [sys.executable, "-m", "elmp.cli", "evaluate", "--problems", str(tmp_path / "p6.json"), "--planner",
           "policy", "--checkpoint", str(files / "tiny.pt"), "--max-steps", "40", "--batch-size", "1", "--threads",
           "1", "--json", str(m), "--records", str(tmp_path / "r.jsonl"), "--chunk", "1", "--quiet"]  # fmt: skip
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    journal = tmp_path / "m.json.partial.jsonl"
    t0 = time.time()
    while time.time() - t0 < 300 and (not journal.exists() or journal.read_bytes().count(b"\n") < 2):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    n_before = journal.read_bytes().count(b"\n") - 1
    assert 1 <= n_before < 6 and not m.exists()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 3, r.stderr  # written; an untrained policy solves nothing
    assert f"resumed: {n_before} of 6" in r.stderr
    assert json.loads(m.read_text())["n"] == 6 and len((tmp_path / "r.jsonl").read_text().splitlines()) == 6
    assert not journal.exists()


def test_records_are_written_compactly_and_read_back_exactly(tmp_path):
    from elmp.evaluation.runner import read_records, write_records
    from elmp.verification.record import TrajectoryRecord

    r = TrajectoryRecord(problem_id="p", env="tabletop", planner="x", n_waypoints=3, success=True,
                         position_error_m=0.01887224462904287, solution_time_s=1.831308474999787)  # fmt: skip
    path = tmp_path / "r.jsonl"
    write_records(str(path), [r])
    line = path.read_text()
    assert line.count("\n") == 1 and ", " not in line and ": " not in line
    assert read_records(str(path)) == [r]
