"""APG: exact gradients through the rollout, improvement of a poor policy, no expert data, resume."""

import csv

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.policy.checkpoint import fresh_checkpoint, load_checkpoint, load_policy
from elmp.policy.presets import get_preset
from elmp.training.apg import APGConfig, APGLossWeights, apg_rollout, train_apg

TINY_OBS = get_preset("tiny").observation
TINY_NET = get_preset("tiny").network("elmp")
Q0 = np.array([-0.4, -0.3, 0.0, -2.4, 0.0, 2.1, 0.8])
Q_GOAL = Q0 + np.array([0.3, 0.15, 0.0, 0.2, 0.0, 0.05, 0.0])


def fixed_problem(model):
    """A block beside the hand at the start; the target is the TCP pose of a nearby configuration."""
    from elmp.geometry.transforms import matrix_to_quat_np
    from elmp.types import Problem

    fk = model.tcp(model.frames(torch.tensor(np.stack([Q0, Q_GOAL]), dtype=model.dtype))).detach().numpy()
    T0, T = fk[0], fk[1]
    block = [float(T0[0, 3]), float(T0[1, 3]) - 0.1, float(T0[2, 3])]
    return Problem.from_dict({
        "id": "apg-fixed-0", "env": "tabletop",
        "scene": {"obstacles": [{"type": "box", "name": "block", "center": block, "quaternion": [1, 0, 0, 0],
                                 "half_extents": [0.04, 0.03, 0.06]}]},
        "tool": None, "start": Q0.tolist(), "hard": False,
        "target": {"position": T[:3, 3].tolist(), "quaternion": matrix_to_quat_np(T[:3, :3]).tolist()},
    })  # fmt: skip


@pytest.fixture(scope="module")
def problem_file(tmp_path_factory):
    from elmp.problems.io import save_problems
    from elmp.robot.model import RobotModel

    path = tmp_path_factory.mktemp("apg") / "p.json"
    save_problems([fixed_problem(RobotModel(dtype=torch.float64))], str(path))
    return str(path)


def test_rollout_gradient_matches_finite_differences():
    from elmp.geometry.sdf import pack_scenes
    from elmp.policy.checkpoint import load_policy
    from elmp.policy.observation import stack_statics
    from elmp.policy.rollout import target_matrices

    policy = load_policy(fresh_checkpoint(TINY_NET, TINY_OBS, seed=3), dtype=torch.float64)
    net, builder = policy.net, policy.builder
    net.action_scale.fill_(0.1)
    p = fixed_problem(builder.model)
    st = stack_statics([builder.statics(p, np.random.default_rng(0))])
    scenes = pack_scenes([p.scene], dtype=torch.float64)
    q0 = torch.as_tensor(Q0[None], dtype=torch.float64)
    Tt = target_matrices([p], torch.float64)
    w = APGLossWeights(w_cartesian=0.5)

    def loss():
        return apg_rollout(net, builder, q0, st, scenes, Tt, 3, w, checkpoint_steps=True).loss

    net.zero_grad()
    loss().backward()
    rng = np.random.default_rng(0)
    params = [p_ for p_ in net.parameters() if p_.requires_grad]
    checked = 0
    for param in [params[0], params[len(params) // 2], params[-2], params[-1]]:
        flat, grad = param.data.view(-1), param.grad.view(-1)
        for i in rng.choice(flat.numel(), size=min(3, flat.numel()), replace=False):
            old, eps = float(flat[i]), 1e-6
            with torch.no_grad():
                flat[i] = old + eps
                up = float(loss())
                flat[i] = old - eps
                down = float(loss())
                flat[i] = old
            fd = (up - down) / (2 * eps)
            assert abs(fd - float(grad[i])) <= 1e-5 + 1e-4 * abs(fd), (param.shape, int(i), fd, float(grad[i]))
            checked += 1
    assert checked >= 8


def gradients_by_checkpointing(net_cfg, modes) -> list[list[torch.Tensor]]:
    """The parameter gradients of one 4-step float64 rollout of a fresh ``net_cfg`` network, once
    per ``checkpoint_steps`` value in ``modes``."""
    from elmp.geometry.sdf import pack_scenes
    from elmp.policy.checkpoint import load_policy
    from elmp.policy.observation import stack_statics
    from elmp.policy.rollout import target_matrices

    policy = load_policy(fresh_checkpoint(net_cfg, TINY_OBS, seed=4), dtype=torch.float64)
    net, builder = policy.net, policy.builder
    p = fixed_problem(builder.model)
    st = stack_statics([builder.statics(p, np.random.default_rng(0))])
    args = (torch.as_tensor(Q0[None]), st, pack_scenes([p.scene], dtype=torch.float64),
            target_matrices([p], torch.float64), 4, APGLossWeights())  # fmt: skip
    grads = []
    for ck in modes:
        net.zero_grad()
        apg_rollout(net, builder, *args, checkpoint_steps=ck).loss.backward()
        grads.append([q.grad.clone() for q in net.parameters() if q.grad is not None])
    assert grads[0]
    return grads


def test_checkpointed_and_plain_rollouts_give_the_same_gradient():
    for a, b in zip(*gradients_by_checkpointing(TINY_NET, (True, False))):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-12)


def test_checkpointing_by_default_only_for_the_pointnet_kinds():
    """The local net keeps its activations (small), PointNet++ nets recompute them; forced either
    way, a local rollout's gradient is the same."""
    from elmp.policy.checkpoint import load_policy
    from elmp.training.apg import wants_checkpointing

    local = get_preset("tiny").network("local")
    assert not wants_checkpointing(load_policy(fresh_checkpoint(local, TINY_OBS)).net)
    assert wants_checkpointing(load_policy(fresh_checkpoint(TINY_NET, TINY_OBS)).net)
    for a, b in zip(*gradients_by_checkpointing(local, (None, True))):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-12)


def read_rows(out):
    with open(out[:-3] + ".logs/metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_apg_improves_a_poor_policy_within_a_fixed_budget(problem_file, tmp_path):
    """A fresh network (random increments) starts inside a block, 29 cm from where its rollout
    ends up; 40 APG iterations must bring the final TCP near the target and the collision hinge
    down (measured: 28.6 -> 5.9 cm, hinge 2.83 -> 0.10; the first steps cannot leave the block)."""
    ck = fresh_checkpoint(TINY_NET, TINY_OBS, seed=0)
    out = str(tmp_path / "apg.pt")
    cfg = APGConfig(out=out, problems=problem_file, horizon=6, batch_size=1, max_steps=40, lr=1e-2, lr_decay=1.0,
                    val_n=0, progress=False, checkpoint_every=1000)  # fmt: skip
    train_apg(cfg, ck)
    rows = read_rows(out)
    first, last = rows[0], rows[-1]
    pos0, pos1 = float(first["position_error"]), float(last["position_error"])
    env0, env1 = float(first["env"]), float(last["env"])
    assert pos0 > 0.15 and env0 > 0.1, (pos0, env0)  # the deliberately poor start
    assert pos1 < 0.09 and pos1 < 0.35 * pos0, (pos0, pos1)
    assert env1 < 0.1 * env0, (env0, env1)


def test_apg_reads_no_expert_data(problem_file, tmp_path, monkeypatch):
    import h5py

    import elmp.data.dataset as dataset

    def refuse(*a, **k):
        raise AssertionError("the APG path opened expert data")

    monkeypatch.setattr(h5py, "File", refuse)
    monkeypatch.setattr(dataset.ExpertDataset, "__init__", refuse)
    out = str(tmp_path / "n.pt")
    cfg = APGConfig(out=out, envs=("cubby",), horizon=2, batch_size=2, max_steps=1, val_n=2, val_steps=2,
                    val_every=1, progress=False)  # fmt: skip
    ck = train_apg(cfg, fresh_checkpoint(TINY_NET, TINY_OBS))
    assert ck["stage"] == "apg" and ck["step"] == 1 and "val_success" in ck["metrics"]


def test_apg_resume_is_exact(problem_file, tmp_path):
    base = dict(problems=problem_file, horizon=3, batch_size=1, lr=1e-3, val_n=0, progress=False)
    init = fresh_checkpoint(TINY_NET, TINY_OBS, seed=1)
    a = train_apg(APGConfig(out=str(tmp_path / "a.pt"), max_steps=4, **base), init)
    train_apg(APGConfig(out=str(tmp_path / "b.pt"), max_steps=2, **base), init)
    b = train_apg(APGConfig(out=str(tmp_path / "b.pt"), max_steps=4, **base), init)
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert load_checkpoint(str(tmp_path / "b.pt"))["init"]["stage"] == "init"
    assert [r["step"] for r in read_rows(str(tmp_path / "b.pt"))] == ["1", "2", "3", "4"]


def test_bad_config_is_named():
    with pytest.raises(InputError) as e:
        APGConfig(out="x.pt", envs=("kitchen",))
    assert e.value.field == "env"
    with pytest.raises(InputError) as e:
        APGConfig(out="x.pt", seed=9000)  # a benchmark seed
    assert e.value.field == "seed"
    with pytest.raises(InputError) as e:
        APGConfig(out="x.pt", envs=())
    assert e.value.field == "envs"


def test_problem_stream_mixes_a_file_with_fresh_problems(problem_file):
    """--problems-fraction: that share of each batch from the file (e.g. DAgger states), the rest
    sampled as without a file; deterministic in the item number."""
    from elmp.training.apg import ProblemStream

    [from_file] = ProblemStream(APGConfig(out="x.pt", problems=problem_file)).batch(0, 1)
    only_file = ProblemStream(APGConfig(out="x.pt", problems=problem_file)).batch(0, 8)
    assert all(p.id == from_file.id for p in only_file)
    cfg = APGConfig(out="x.pt", problems=problem_file, problems_fraction=0.5, envs=("cubby",))
    mixed = ProblemStream(cfg).batch(0, 16)
    ids = [p.id for p in mixed]
    assert 0 < ids.count(from_file.id) < 16
    fresh = ProblemStream(APGConfig(out="x.pt", envs=("cubby",))).batch(0, 16)
    assert all(a.id == b.id for a, b in zip(mixed, fresh) if a.id != from_file.id)  # the same fresh problems
    assert [p.id for p in ProblemStream(cfg).batch(0, 16)] == ids
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(InputError, match="problems_fraction|in \\(0, 1\\]"):
            APGConfig(out="x.pt", problems=problem_file, problems_fraction=bad, envs=("cubby",))
    with pytest.raises(InputError) as e:
        APGConfig(out="x.pt", envs=("cubby",), problems_fraction=0.5)  # no file
    assert e.value.field == "problems_fraction"
    with pytest.raises(InputError) as e:
        APGConfig(out="x.pt", problems=problem_file, problems_fraction=0.5, envs=())  # no families for the rest
    assert e.value.field == "envs"


def test_cli_finetune(problem_file, tmp_path, capsys):
    from elmp.cli import main
    from elmp.policy.checkpoint import save_checkpoint

    init = tmp_path / "init.pt"
    save_checkpoint(str(init), fresh_checkpoint(TINY_NET, TINY_OBS))
    out = tmp_path / "ft.pt"
    argv = ["finetune", "--checkpoint", str(init), "--problems", problem_file, "--out", str(out), "--horizon", "2",
            "--batch-size", "1", "--max-steps", "2", "--val-n", "0", "--quiet", "--w-cartesian", "0.1"]  # fmt: skip
    assert main(argv) == 0
    assert "APG fine-tuned to step 2" in capsys.readouterr().out
    ck = load_checkpoint(str(out))
    assert ck["config"]["weights"]["w_cartesian"] == 0.1
    assert main(["finetune", "--checkpoint", str(tmp_path / "none.pt"), "--env", "cubby", "--out", str(out) + "x"]) == 2


def test_apg_with_a_goal_configuration_policy(tmp_path):
    """A goal_q policy fine-tunes on sampled problems (their goal configurations reach the net)."""
    import dataclasses

    net_cfg = dataclasses.replace(TINY_NET, goal_q=True)
    cfg = APGConfig(out=str(tmp_path / "g.pt"), envs=("bin",), horizon=2, batch_size=2, max_steps=1, val_n=1,
                    val_steps=2, val_every=1, progress=False)  # fmt: skip
    ck = train_apg(cfg, fresh_checkpoint(net_cfg, TINY_OBS))
    assert ck["network"]["goal_q"] is True and ck["step"] == 1
    policy = load_policy(ck)
    net, builder = policy.net, policy.builder
    assert builder.goal_q and net.q_encoder[0].in_features == 21


def test_self_margins_relax_only_structurally_near_pairs():
    from elmp.robot.model import RobotModel
    from elmp.training.apg import self_margins

    model = RobotModel(dtype=torch.float32)
    eps = 0.03
    m = self_margins(model, eps, n=6000, seed=1)
    assert m.shape == (model.self_pairs.shape[0],) and bool((m <= eps).all()) and bool((m >= 0).all())
    relaxed = torch.nonzero(m < eps).flatten()
    assert 0 < len(relaxed) <= 5  # a few wrist pairs, not the arm's real approaches
    # independent recount on other configurations: the relaxed pairs are within eps most of the time
    g = torch.Generator().manual_seed(7)
    q = model.lower + (model.upper - model.lower) * torch.rand(3000, 7, generator=g)
    with torch.no_grad():
        d = model.self_distance(model.frames(q))
    d = d[d.amin(1) > 0]
    near = (d < eps).float().mean(0)
    assert bool((near[relaxed] > 0.4).all())
    others = torch.ones_like(near, dtype=torch.bool)
    others[relaxed] = False
    assert bool((near[others] < 0.6).all())
    # along a valid configuration the hinge with these margins is (nearly) zero, with one eps it is not
    q0 = torch.as_tensor(Q0[None], dtype=torch.float32)
    d0 = model.self_distance(model.frames(q0))[0]
    assert float(torch.relu(m - d0).sum()) < 0.5 * float(torch.relu(eps - d0).sum())


def test_target_loss_forms():
    from elmp.training.apg import target_loss

    T_target = torch.eye(4, dtype=torch.float64)[None]
    for err in (0.01, 0.1):
        T = torch.eye(4, dtype=torch.float64)[None].clone()
        T[0, 0, 3] = err
        T.requires_grad_(True)
        sq = target_loss(T, T_target, 0.1)
        (g_sq,) = torch.autograd.grad(sq.sum(), T)
        d = target_loss(T, T_target, 0.1, "distance")
        (g_d,) = torch.autograd.grad(d.sum(), T)
        assert float(sq.detach()) == pytest.approx(err**2) and float(d.detach()) == pytest.approx(err, abs=1e-6)
        assert float(g_sq[0, 0, 3]) == pytest.approx(2 * err)  # vanishes at the target
        assert float(g_d[0, 0, 3]) == pytest.approx(1.0)  # keeps its size
    with pytest.raises(InputError, match="target_form"):
        APGConfig(out="x.pt", weights=APGLossWeights(target_form="cubic"))


def test_resume_restores_the_torch_rng(problem_file, tmp_path):
    """APG saves torch's RNG state; resuming must restore it (it was saved and never read)."""
    base = dict(problems=problem_file, horizon=2, batch_size=1, lr=1e-3, val_n=0, progress=False)
    out = str(tmp_path / "r.pt")
    ck = train_apg(APGConfig(out=out, max_steps=1, **base), fresh_checkpoint(TINY_NET, TINY_OBS, seed=1))
    torch.manual_seed(12345)  # anything else
    train_apg(APGConfig(out=out, max_steps=1, **base), fresh_checkpoint(TINY_NET, TINY_OBS, seed=1))  # resumes, 0 steps
    assert torch.equal(torch.get_rng_state(), ck["rng"])


def test_fp16_uses_a_gradient_scaler(problem_file, tmp_path, monkeypatch):
    calls = []
    scale = torch.amp.GradScaler.scale
    monkeypatch.setattr(torch.amp.GradScaler, "scale", lambda self, x: calls.append(1) or scale(self, x))
    base = dict(problems=problem_file, horizon=2, batch_size=1, lr=1e-3, val_n=0, progress=False)
    train_apg(APGConfig(out=str(tmp_path / "f.pt"), max_steps=1, amp="fp16", **base),
              fresh_checkpoint(TINY_NET, TINY_OBS, seed=1))  # fmt: skip
    assert calls, "fp16 APG must scale the loss"
    with pytest.raises(InputError) as e:
        APGConfig(out="x.pt", envs=("tabletop",), amp="fp8")
    assert e.value.field == "amp"


def test_killed_anywhere_then_rerun_gives_the_uninterrupted_result(problem_file, tmp_path, killed_run):
    """SIGKILL a finetune run at a random moment (checkpoints every iteration, written
    atomically), rerun the same command: the final weights equal an uninterrupted run's, bit for bit."""
    import os
    import subprocess
    import sys

    from elmp.policy.checkpoint import save_checkpoint

    init = tmp_path / "init.pt"
    save_checkpoint(str(init), fresh_checkpoint(TINY_NET, TINY_OBS, seed=3))

    def cmd(out):
        return [sys.executable, "-m", "elmp.cli", "finetune", "--checkpoint", str(init), "--problems", problem_file,
                "--out", str(out), "--horizon", "3", "--batch-size", "1", "--max-steps", "12", "--val-n", "0",
                "--lr", "1e-3", "--checkpoint-every", "1", "--threads", "1", "--quiet"]  # fmt: skip

    ref = tmp_path / "ref.pt"
    subprocess.run(cmd(ref), env=dict(os.environ, OMP_NUM_THREADS="1"), check=True, capture_output=True, timeout=600)
    out = tmp_path / "k.pt"
    killed_at = killed_run(cmd(out), out, seed=11)
    a, b = load_checkpoint(str(ref)), load_checkpoint(str(out))
    assert b["step"] == 12 and killed_at < 12, killed_at  # really interrupted
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]  # no half-written file left


def test_rollout_with_the_clearance_projection():
    """Straight-through: the states are the projected ones (clearer of the block than the network's
    own), the gradient still reaches the network, and 0 iterations is the plain rollout."""
    from elmp.geometry.sdf import pack_scenes
    from elmp.policy.clearance import ClearanceConfig, CloudClearance
    from elmp.policy.observation import stack_statics
    from elmp.policy.rollout import target_matrices

    policy = load_policy(fresh_checkpoint(TINY_NET, TINY_OBS, seed=3), dtype=torch.float64)
    net, builder = policy.net, policy.builder
    net.action_scale.fill_(0.1)
    model = builder.model
    p = fixed_problem(model)
    st = stack_statics([builder.statics(p, np.random.default_rng(0))])
    args = (torch.as_tensor(Q0[None]), st, pack_scenes([p.scene], dtype=torch.float64),
            target_matrices([p], torch.float64), 4, APGLossWeights())  # fmt: skip
    cfg = ClearanceConfig(margin=0.15, iterations=3, step=2.0, taper=0.0, cloud_points=0)  # the observation cloud
    plain = apg_rollout(net, builder, *args)
    off = apg_rollout(net, builder, *args, clearance=ClearanceConfig(iterations=0))
    torch.testing.assert_close(off.q, plain.q, rtol=0, atol=0)
    net.zero_grad()
    proj = apg_rollout(net, builder, *args, clearance=cfg)
    proj.loss.backward()
    grads = [q.grad for q in net.parameters() if q.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads) and any(g.abs().sum() > 0 for g in grads)
    cc = CloudClearance(model, st["scene"], st["tool_spheres"], st["has_scene"], cfg)

    def worst(Q):
        with torch.no_grad():
            return float(cc.distances(model.frames(Q[0, 1:]), torch.zeros(len(Q[0]) - 1, dtype=torch.long))[0].amin())

    assert not torch.equal(proj.q, plain.q)
    assert worst(proj.q) > worst(plain.q)


def test_teacher_labels_are_the_projected_step_on_the_networks_own_states():
    """Teacher-student: the rollout follows the network (the same states as without a teacher),
    the teacher term is exactly Σ_t ‖q_t − project(q_t)‖² / H with the planners' projection at
    each of those states, and its gradient reaches the network."""
    from dataclasses import replace

    from elmp.geometry.sdf import pack_scenes
    from elmp.policy.clearance import ClearanceConfig, clearance_for
    from elmp.policy.observation import stack_statics
    from elmp.policy.rollout import target_matrices
    from elmp.training.apg import teacher_step

    policy = load_policy(fresh_checkpoint(TINY_NET, TINY_OBS, seed=3), dtype=torch.float64)
    net, builder = policy.net, policy.builder
    net.action_scale.fill_(0.1)
    model = builder.model
    p = fixed_problem(model)
    st = stack_statics([builder.statics(p, np.random.default_rng(0))])
    T = target_matrices([p], torch.float64)
    w = APGLossWeights()
    args = (torch.as_tensor(Q0[None]), st, pack_scenes([p.scene], dtype=torch.float64), T, 4)
    cfg = ClearanceConfig(margin=0.15, iterations=3, step=2.0, taper=0.0, cloud_points=0)
    plain = apg_rollout(net, builder, *args, w)
    taught = apg_rollout(net, builder, *args, replace(w, w_teacher=2.0), clearance=cfg, follow_projection=False)
    torch.testing.assert_close(taught.q, plain.q, rtol=0, atol=0)  # the network's own states
    guard = clearance_for(model, cfg, st, T[:, :3, 3])
    expected = sum(float((q - guard.project(q)).square().sum()) for q in taught.q[0, 1:, None]) / 4
    assert expected > 0
    assert taught.terms["teacher"].item() == pytest.approx(expected, rel=1e-12)
    for q in taught.q[0, 1:, None]:
        torch.testing.assert_close(teacher_step(guard, q), guard.project(q), rtol=0, atol=0)
    assert taught.loss.item() == pytest.approx(plain.loss.item() + 2.0 * expected, rel=1e-9)
    net.zero_grad()
    taught.loss.backward()
    assert any(q.grad is not None and q.grad.abs().sum() > 0 for q in net.parameters())


def test_apg_problems_of_a_family_do_not_depend_on_the_family_list():
    from elmp.problems.seeds import APG_BASE, family_seed, seed_of
    from elmp.training.apg import ProblemStream
    from elmp.training.config import APGConfig

    alone = ProblemStream(APGConfig(out="unused.pt", envs=("cubby",)))
    mixed = ProblemStream(APGConfig(out="unused.pt", envs=("tabletop", "cubby")))
    a = [alone._sampled(k) for k in range(2)]  # cubby problems 0 and 1
    b = [mixed._sampled(2 * k + 1) for k in range(2)]  # the same, interleaved with tabletop's
    assert [p.id for p in a] == [p.id for p in b]
    assert [p.start for p in a] == [p.start for p in b]
    assert seed_of(a[0].id) == family_seed("cubby", APG_BASE)
