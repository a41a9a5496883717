"""Teacher-student rounds (elmp.training.distill): exact labels, resumable label files, BC on them."""

import dataclasses

import h5py
import numpy as np
import pytest
import torch

from elmp.checkpoints import shipped_path
from elmp.errors import InputError
from elmp.planning.policy import DEFAULT_CLEARANCE, DEFAULT_HOMING
from elmp.policy.checkpoint import load_policy
from elmp.policy.observation import stack_statics
from elmp.policy.rollout import rollout
from elmp.problems.sampling import sample_problem_at
from elmp.training import distill
from elmp.training.distill import LabelConfig, Labels, make_labels, statics_seed


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return load_policy(shipped_path())


@pytest.fixture(scope="module")
def problems():
    return [sample_problem_at(e, 30_000, i) for i, e in enumerate(("tabletop", "cubby"))]


def _statics(policy, problems, seeds):
    return stack_statics([policy.builder.statics(p, np.random.default_rng(s)) for p, s in zip(problems, seeds)])


def test_labels_are_exactly_the_policys_step_from_the_students_state(policy, problems):
    seeds = [statics_seed(30_000, i) for i in range(len(problems))]
    st = _statics(policy, problems, seeds)
    kw = dict(statics=st, clearance=DEFAULT_CLEARANCE, clearance_seeds=seeds, homing=DEFAULT_HOMING)
    r = rollout(policy.net, policy.builder, problems, 12, teacher=True, **kw)
    for t in (0, 5, 11):  # the policy itself, started at the student's state t, steps to the label
        assert all(len(L) > t for L in r.labels)
        moved = [dataclasses.replace(p, start=tuple(map(float, c[t]))) for p, c in zip(problems, r.configurations)]
        one = rollout(policy.net, policy.builder, moved, 1, **kw)
        for b in range(len(problems)):
            np.testing.assert_array_equal(one.configurations[b][1], r.labels[b][t])
    # the states follow the network alone: the same as a rollout without any help
    alone = rollout(policy.net, policy.builder, problems, 12, statics=st)
    for b in range(len(problems)):
        np.testing.assert_array_equal(alone.configurations[b], r.configurations[b])
    # and the help changes something (else the labels teach nothing)
    assert any(np.abs(L - c[: len(L)]).max() > 0 for L, c in zip(r.labels, r.configurations))
    assert any(not np.array_equal(L, c[1 : len(L) + 1]) for L, c in zip(r.labels, r.configurations))


def _arrays(path):
    with h5py.File(path, "r") as f:
        return {k: f[k][:] for k in f}


def test_a_killed_label_run_resumes_to_the_same_file(tmp_path, monkeypatch):
    cfg = dict(n=3, chunk=2, max_steps=6, seed=30_000, progress=False)
    whole = tmp_path / "whole.h5"
    s = make_labels(LabelConfig(out=str(whole), **cfg))
    assert s["problems"] == 3 and s["states"] > 0 and not (tmp_path / "whole.h5.parts").exists()

    out = tmp_path / "killed.h5"
    real, calls = distill.label_chunk, []

    def dies_on_the_second(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(distill, "label_chunk", dies_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        make_labels(LabelConfig(out=str(out), **cfg))
    assert not out.exists() and (tmp_path / "killed.h5.parts" / "chunk-00000.npz").exists()
    monkeypatch.setattr(distill, "label_chunk", real)
    s2 = make_labels(LabelConfig(out=str(out), **cfg))
    assert s2["resumed_chunks"] == 1
    a, b = _arrays(whole), _arrays(out)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    # shards of another run are refused, naming what differs; --force-new starts over
    (tmp_path / "other.h5.parts").mkdir()
    make_labels_parts = LabelConfig(out=str(tmp_path / "other.h5"), **{**cfg, "n": 2})
    monkeypatch.setattr(distill, "label_chunk", dies_on_the_second)
    calls.clear()
    with pytest.raises(KeyboardInterrupt):
        make_labels(LabelConfig(out=str(tmp_path / "other.h5"), **cfg))
    monkeypatch.setattr(distill, "label_chunk", real)
    with pytest.raises(InputError, match="n differ"):
        make_labels(make_labels_parts)
    assert make_labels(dataclasses.replace(make_labels_parts, force_new=True))["problems"] == 2
    # a finished run: the same command does nothing; another one is refused
    again = make_labels(LabelConfig(out=str(whole), **cfg))
    assert again["states"] == s["states"] and again["resumed_chunks"] == 2
    with pytest.raises(InputError, match="seed differ"):
        make_labels(LabelConfig(out=str(whole), **{**cfg, "seed": 30_001}))


def test_label_config_refuses_reserved_seeds_and_bad_sizes(tmp_path):
    for kw, field in ((dict(seed=9000), "seed"), (dict(seed=8500), "seed"), (dict(n=0), "n"), (dict(chunk=0), "chunk"),
                      (dict(envs=("mixed",)), "env"), (dict(envs=()), "env")):  # fmt: skip
        with pytest.raises(InputError) as e:
            LabelConfig(out=str(tmp_path / "x.h5"), **kw)
        assert e.value.field == field


def test_bc_on_labels_alone_moves_the_network_toward_the_labels(tmp_path, generated):
    from elmp.training.bc import train_bc
    from elmp.training.config import BCConfig

    lab = tmp_path / "l.h5"
    make_labels(LabelConfig(out=str(lab), n=2, chunk=2, max_steps=8, seed=30_000, progress=False))
    L = Labels([str(lab)])
    assert len(L) == len(L.labels) == len(L.problem) and L.states.shape[1] == 7
    data, _ = generated
    cfg = BCConfig(data=str(data), out=str(tmp_path / "s.pt"), kind="local", goal_q=True, init=shipped_path(),
                   labels=(str(lab),), expert_weight=0.0, labels_batch=64, max_steps=30, lr=3e-4, val_n=0,
                   progress=False, checkpoint_every=1000)  # fmt: skip
    # (lr 3e-4: at 1e-3 the shipped network's Jacobian head overshoots in its first steps on two
    # problems' labels — its push sums over every keypoint, so an Adam step moves it far)

    def label_error(ck):
        p = load_policy(ck)
        st = {k: v for k, v in L.bank(p.builder).items()}
        q = torch.as_tensor(L.states, dtype=torch.float32)
        with torch.no_grad():
            d = p.step(q, p.model.frames(q), p.context(st), torch.as_tensor(L.problem))
        return float((q + d - torch.as_tensor(L.labels, dtype=torch.float32)).square().sum(-1).mean())

    before = label_error(shipped_path())
    train_bc(cfg)
    assert label_error(str(tmp_path / "s.pt")) < 0.7 * before
    # the one-sided clearance term: trained with it, logged beside the label terms
    cl = dataclasses.replace(cfg, out=str(tmp_path / "c.pt"), max_steps=3, label_clearance=10.0)
    train_bc(cl)
    import csv
    import glob

    rows = list(csv.DictReader(open(glob.glob(str(tmp_path / "c.logs" / "*.csv"))[0])))
    assert len(rows) == 3 and all(float(r["label_clearance"]) >= 0 for r in rows)
    for bad in (dict(label_clearance=-1.0), dict(label_clearance_margin=float("nan"))):
        with pytest.raises(InputError) as e:
            dataclasses.replace(cfg, **bad)
        assert e.value.field == next(iter(bad))
    with pytest.raises(InputError, match="labels"):
        BCConfig(data=str(data), out="x.pt", expert_weight=0.0)
    with pytest.raises(InputError, match="local"):
        BCConfig(data=str(data), out="x.pt", kind="elmp", labels=(str(lab),))


def test_planner_network_is_the_policy_with_projection_and_homing_off():
    """``--planner network`` (the paper's protocol) is exactly ``policy`` with both test-time
    layers off; the metrics name it ``network``."""
    from elmp.planning.registry import get_planner
    from elmp.policy.config import ClearanceConfig, HomingConfig

    ps = [sample_problem_at(e, 30_000, i) for i, e in enumerate(("tabletop", "cubby", "dresser"))]
    net = get_planner("network", max_steps=40).plan_many(ps, seed=3)
    off = get_planner("policy", max_steps=40, clearance=ClearanceConfig(iterations=0),
                      homing=HomingConfig(radius=0.0)).plan_many(ps, seed=3)  # fmt: skip
    on = get_planner("policy", max_steps=40).plan_many(ps, seed=3)
    for a, b in zip(net, off):
        np.testing.assert_array_equal(a.configurations, b.configurations)
    assert any(not np.array_equal(a.configurations, c.configurations) for a, c in zip(net, on))
    assert net[0].planner == "network" and get_planner("network").config()["clearance"] is None


def test_corrective_states_are_where_the_label_leaves_the_students_own_next_state():
    """Labels.corrective marks a state whose label differs from the next state of its own run
    (the teacher stepped in), never across problems or step gaps; ``focus`` weighs them."""
    from elmp.training.distill import Labels

    lab = Labels.__new__(Labels)
    lab.states = np.array([[0.0], [0.1], [0.2], [0.0], [0.5]])
    lab.labels = np.array([[0.1], [0.25], [0.3], [0.9], [0.6]])  # state 1's label is not state 2
    lab.problem = np.array([0, 0, 0, 1, 1])
    lab.step = np.array([0, 1, 2, 0, 2])  # problem 1 skips a step: no next state for its first
    assert lab.corrective().tolist() == [False, True, False, False, False]
    w = 1.0 + 4.0 * lab.corrective()
    assert w.tolist() == [1.0, 5.0, 1.0, 1.0, 1.0]


def test_a_weighted_bc_loss_is_the_weighted_mean():
    import torch

    from elmp.robot.model import robot_model
    from elmp.training.losses import bc_loss

    m = robot_model(torch.float64)
    q = torch.zeros(2, 7, dtype=torch.float64) + torch.as_tensor(m.robot.neutral)
    d = torch.tensor([[0.1] * 7, [0.0] * 7], dtype=torch.float64)
    tool = torch.zeros(2, 0, 4, dtype=torch.float64)
    a = bc_loss(m, q, d, q, tool, weight=torch.tensor([1.0, 3.0], dtype=torch.float64))
    b = bc_loss(m, q, d, q, tool)
    assert abs(float(a["action"]) - (1 * 0.07 + 3 * 0.0) / 4) < 1e-12
    assert abs(float(b["action"]) - 0.07 / 2) < 1e-12


def test_resample_steps_keeps_the_ends_and_bounds_every_step():
    path = np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.25]])
    out = distill.resample_steps(path, 0.1)
    np.testing.assert_array_equal(out[0], path[0]), np.testing.assert_array_equal(out[-1], path[-1])
    assert np.abs(np.diff(out, axis=0)).max() <= 0.1 + 1e-12
    assert len(out) == 7  # (0.55 rad of path in steps of at most 0.1: 6 equal steps)
    # every point lies on the polyline: on its first leg (y = 0) or its second (x = 0.3)
    assert np.all((np.abs(out[:, 1]) < 1e-12) | (np.abs(out[:, 0] - 0.3) < 1e-12))


def test_recovery_labels_the_hybrids_verified_path_from_before_the_students_collision(policy):
    from elmp.planning.registry import get_planner
    from elmp.types import Trajectory
    from elmp.verification.verify import verify

    # the shipped network alone collides on the first, not on the second
    problems = [sample_problem_at("dresser", 30100, 2), sample_problem_at("tabletop", 30100, 0)]
    seeds = [statics_seed(30100, i) for i in (2, 0)]
    rec = distill.Recovery(get_planner("hybrid"), back=3, step=0.05)
    a = distill.label_chunk(policy, problems, seeds, DEFAULT_CLEARANCE, DEFAULT_HOMING, 150, rec)
    plain = distill.label_chunk(policy, problems, seeds, DEFAULT_CLEARANCE, DEFAULT_HOMING, 150)
    assert len(a["reached"]) == 3 and a["planned"].all() and a["statics_seed"][2] == seeds[0]
    own = a["problem"] < 2  # the students' own states and labels are those of a round without recovery
    for k in ("states", "labels", "step"):
        np.testing.assert_array_equal(a[k][own], plain[k])
    S, L = a["states"][a["problem"] == 2], a["labels"][a["problem"] == 2]
    # the branch starts at a state the student visited, `back` steps before its first collision
    student = plain["states"][plain["problem"] == 0]
    path = np.vstack([student, plain["labels"][plain["problem"] == 0][-1:]])
    traj, _ = verify(problems[0], Trajectory(problems[0].id, path))
    first = traj.extras["collision"]["waypoint"]
    hits = np.nonzero(np.abs(student - S[0]).max(1) == 0)[0]
    assert len(hits) and hits[0] <= max(0, first - 3)
    # each label is the next labelled state, no joint moving more than the step
    np.testing.assert_array_equal(S[1:], L[:-1])
    assert np.abs(L - S).max() <= 0.05 + 1e-12
    # and the labelled path is a verified success of the branch problem (the independent continuous check)
    branch = dataclasses.replace(problems[0], start=tuple(map(float, S[0])))
    ok, _ = verify(branch, Trajectory(branch.id, np.vstack([S, L[-1:]])))
    assert ok.extras["success"]


def test_teacher_labels_cli_takes_the_teachers_projection_and_homing(tmp_path):
    """--clearance-* / --homing-* set the teacher's projection and homing (here the network's own
    observation cloud, a larger homing radius): the file says so and equals the same LabelConfig's."""
    import json

    from elmp.cli import main

    out = tmp_path / "cli.h5"
    rc = main(["teacher-labels", "--n", "2", "--chunk", "2", "--max-steps", "5", "--seed", "30000", "--out", str(out),
               "--clearance-cloud-points", "0", "--homing-radius", "0.05", "--threads", "1", "--quiet"])  # fmt: skip
    assert rc == 0
    with h5py.File(out, "r") as f:
        ident = json.loads(f.attrs["identity"])
    assert ident["clearance"]["cloud_points"] == 0 and ident["clearance"]["margin"] == DEFAULT_CLEARANCE.margin
    assert ident["homing"]["radius"] == 0.05 and ident["homing"]["max_step"] == DEFAULT_HOMING.max_step
    same = tmp_path / "api.h5"
    clr = {**dataclasses.asdict(DEFAULT_CLEARANCE), "cloud_points": 0}
    hom = {**dataclasses.asdict(DEFAULT_HOMING), "radius": 0.05}
    make_labels(LabelConfig(out=str(same), n=2, chunk=2, max_steps=5, seed=30_000, threads=1, progress=False,
                            clearance=clr, homing=hom))  # fmt: skip
    a, b = _arrays(out), _arrays(same)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    # without the flags: the planners' defaults, as before
    plain = tmp_path / "plain.h5"
    assert main(["teacher-labels", "--n", "1", "--chunk", "1", "--max-steps", "3", "--seed", "30000", "--out",
                 str(plain), "--threads", "1", "--quiet"]) == 0  # fmt: skip
    with h5py.File(plain, "r") as f:
        assert json.loads(f.attrs["identity"])["clearance"]["cloud_points"] == DEFAULT_CLEARANCE.cloud_points
