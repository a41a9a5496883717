"""BC training on a small real expert file: loss goes down, exact save/load, exact resume, DDP."""

import csv
import os
import subprocess
import sys
import textwrap

import pytest
import torch

from elmp.errors import InputError
from elmp.policy.checkpoint import load_checkpoint, load_policy
from elmp.training.bc import BCConfig, train_bc


def cfg(data, out, **kw):
    base = dict(data=str(data), out=str(out), val_n=0, progress=False, lr=1e-3, checkpoint_every=1000)
    base.update(kw)
    return BCConfig(**base)


def rows(out):
    with open(str(out)[:-3] + ".logs/metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def full_batch_run(generated, tmp_path_factory):
    """Three full-batch steps (every sample in each batch), with one validation rollout."""
    from elmp.data.dataset import ExpertDataset

    n = len(ExpertDataset(str(generated[0])))
    out = tmp_path_factory.mktemp("bc") / "bc.pt"
    ck = train_bc(cfg(generated[0], out, max_steps=3, batch_size=n, val_n=2, val_every=3, val_steps=5, lr=1e-4))
    return out, ck


def test_two_steps_lower_the_loss(full_batch_run):
    out, ck = full_batch_run
    r = rows(out)
    assert [int(x["step"]) for x in r] == [1, 2, 3]
    loss = [float(x["loss"]) for x in r]  # each row: the loss before that step's update
    assert loss[2] < loss[0], loss
    assert 0.0 <= float(r[2]["val_success"]) <= 1.0 and r[2]["val_position_error"] != ""
    assert ck["step"] == 3 and os.path.exists(str(out)[:-3] + ".best.pt")


def test_checkpoint_round_trip_is_exact(full_batch_run, generated):
    from elmp.data.dataset import ExpertDataset
    from elmp.policy.observation import stack_statics

    out, ck = full_batch_run
    disk = load_checkpoint(str(out))
    for k, v in ck["model"].items():
        assert torch.equal(v, disk["model"][k]), k
    assert disk["config"]["data"] == str(generated[0]) and disk["normalisation"]["action_scale"]
    assert disk["code_version"]["package"] and disk["observation"]["n_scene"] == 2048
    policy = load_policy(ck)
    net_a, builder = policy.net, policy.builder
    net_b = load_policy(str(out)).net
    ds = ExpertDataset(str(generated[0]))
    st = stack_statics([ds.statics(0), ds.statics(1)])
    q = torch.as_tensor(ds.trajectories[:2, 5], dtype=torch.float32)
    obs = builder.build(q, builder.model.frames(q), st)
    with torch.no_grad():
        assert torch.equal(net_a(obs), net_b(obs))


def test_resume_continues_exactly(generated, tmp_path):
    a = train_bc(cfg(generated[0], tmp_path / "a.pt", max_steps=4, batch_size=16))
    train_bc(cfg(generated[0], tmp_path / "b.pt", max_steps=2, batch_size=16))
    b = train_bc(cfg(generated[0], tmp_path / "b.pt", max_steps=4, batch_size=16))  # resumes at step 2
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert [int(x["step"]) for x in rows(tmp_path / "b.pt")] == [1, 2, 3, 4]
    assert [x["loss"] for x in rows(tmp_path / "a.pt")] == [x["loss"] for x in rows(tmp_path / "b.pt")]


def test_bad_inputs_are_named(generated, tmp_path):
    with pytest.raises(InputError) as e:
        train_bc(cfg(tmp_path / "missing.h5", tmp_path / "x.pt"))
    assert e.value.field == "data"
    with pytest.raises(InputError) as e:
        cfg(generated[0], tmp_path / "x.pt", kind="transformer")
    assert e.value.field == "kind"
    with pytest.raises(InputError) as e:
        cfg(generated[0], tmp_path / "x.pt", lr=float("nan"))
    assert e.value.field == "lr"
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError) as e:
        load_checkpoint(str(junk))
    assert e.value.field == "checkpoint"
    train_bc(cfg(generated[0], tmp_path / "m.pt", max_steps=1, batch_size=8))
    with pytest.raises(InputError) as e:  # resuming a different network into the same file
        train_bc(cfg(generated[0], tmp_path / "m.pt", max_steps=2, batch_size=8, kind="mpinets"))
    assert e.value.field == "out"
    with pytest.raises(InputError) as e:  # fine-tuning another network's weights: named, not a size mismatch
        train_bc(cfg(generated[0], tmp_path / "n.pt", max_steps=1, batch_size=8, init=str(tmp_path / "m.pt"),
                     goal_q=True))  # fmt: skip
    assert e.value.field == "init" and "goal_q" in str(e.value)


def test_cli_train_bc(generated, tmp_path, capsys):
    from elmp.cli import main

    out = tmp_path / "cli.pt"
    argv = ["train-bc", "--data", str(generated[0]), "--out", str(out), "--max-steps", "2", "--batch-size", "8",
            "--val-n", "0", "--kind", "bbox", "--quiet"]  # fmt: skip
    assert main(argv) == 0
    assert "trained bbox (cpu) to step 2" in capsys.readouterr().out
    assert load_checkpoint(str(out))["tool_points"] is False
    assert main(["train-bc", "--data", str(tmp_path / "nope.h5"), "--out", str(out)]) == 2


def _two_ranks(tmp_path, bc_args: str) -> dict:
    """train_bc(BCConfig(<bc_args>, out=ddp.pt)) on 2 ranks under torchrun -> rank 0's weights,
    after checking that both ranks hold identical weights."""
    script = tmp_path / "ddp.py"
    script.write_text(
        textwrap.dedent(f"""
        import os, torch
        from elmp.training.bc import BCConfig, train_bc
        ck = train_bc(BCConfig({bc_args}, out={str(tmp_path / "ddp.pt")!r}, val_n=0, progress=False, lr=1e-3))
        torch.save(ck["model"], {str(tmp_path)!r} + f"/rank{{os.environ['RANK']}}.pt")
    """)
    )
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_PORT")}
    env["OMP_NUM_THREADS"] = "1"
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
    r = subprocess.run([*torchrun, str(script)], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    w0, w1 = (torch.load(tmp_path / f"rank{i}.pt", weights_only=True) for i in range(2))
    for k in w0:
        assert torch.equal(w0[k], w1[k]), k
    return w0


def test_ddp_two_ranks_hold_identical_weights(generated, tmp_path):
    w0 = _two_ranks(tmp_path, f"data={str(generated[0])!r}, max_steps=3, batch_size=8")
    ck = load_checkpoint(str(tmp_path / "ddp.pt"))
    assert ck["step"] == 3 and ck["data"]["trajectories"] >= 5
    torch.manual_seed(0)  # train_bc's init under seed 0: training moved the weights
    from elmp.policy.networks import PolicyNet
    from elmp.policy.presets import get_preset

    p = get_preset("cpu")
    init = PolicyNet(p.network("elmp"), (p.observation.n_robot, p.observation.n_scene, p.observation.n_target))
    assert any(not torch.equal(v, w0[k]) for k, v in init.state_dict().items() if k != "action_scale")


def test_goal_q_training_validates_with_goal_configurations(generated, tmp_path):
    """In-training validation of a goal_q net sees the problems' goal configurations: its numbers
    equal an independent validation of the saved checkpoint on the same problems."""
    from elmp.training.bc import validate, validation_problems

    c = cfg(generated[0], tmp_path / "g.pt", max_steps=2, batch_size=32, goal_q=True, val_n=3, val_every=2,
            val_steps=6)  # fmt: skip
    ck = train_bc(c)
    assert ck["network"]["goal_q"] is True
    policy = load_policy(ck)
    net, builder = policy.net, policy.builder
    assert builder.goal_q
    again = validate(net, builder, validation_problems(c), c.val_steps, seed=c.val_seed)
    assert again["val_position_error"] == pytest.approx(ck["metrics"]["val_position_error"], rel=1e-4)


LOCAL = dict(kind="local", preset="tiny", batch_size=2, traj_steps=5, goal_q=True)


def test_local_kind_trains_by_trajectory_and_resumes_exactly(generated, tmp_path):
    """Trajectory batches (each problem encoded once, several of its waypoints stepped): the loss
    falls on a repeated batch and a stopped run resumes to the same weights and the same rows."""
    a = train_bc(cfg(generated[0], tmp_path / "a.pt", max_steps=4, **LOCAL))
    train_bc(cfg(generated[0], tmp_path / "b.pt", max_steps=2, **LOCAL))
    b = train_bc(cfg(generated[0], tmp_path / "b.pt", max_steps=4, **LOCAL))
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert [x["loss"] for x in rows(tmp_path / "a.pt")] == [x["loss"] for x in rows(tmp_path / "b.pt")]
    assert a["network"]["kind"] == "local" and a["robot"] == "panda"
    policy_net = load_policy(str(tmp_path / "a.pt")).net
    assert policy_net.cfg.kind == "local"


def test_trajectory_steps_are_a_seeded_subset():
    from elmp.training.bc import trajectory_steps

    rows_, t = trajectory_steps(3, 49, 49, 0, 7)
    assert rows_.tolist() == [i for i in range(3) for _ in range(49)] and t.tolist() == list(range(49)) * 3
    rows_, t = trajectory_steps(3, 49, 5, 0, 7)
    assert len(t) == 15 and all(len(set(t[i * 5 : (i + 1) * 5].tolist())) == 5 for i in range(3))
    assert torch.equal(t, trajectory_steps(3, 49, 5, 0, 7)[1])
    assert not torch.equal(t, trajectory_steps(3, 49, 5, 0, 8)[1])


def test_ddp_local_kind_averages_gradients(generated, tmp_path):
    """The local kind is called through context/step, not forward: its gradients are averaged by
    hand, so the two ranks still hold identical weights."""
    _two_ranks(tmp_path, f"data={str(generated[0])!r}, max_steps=2, **{LOCAL!r}")


def test_killed_anywhere_then_rerun_gives_the_uninterrupted_result(generated, tmp_path, killed_run):
    """SIGKILL a train-bc run at a random moment (checkpoints every step, written atomically),
    rerun the same command: the final weights equal an uninterrupted run's, bit for bit."""

    def cmd(out):
        return [sys.executable, "-m", "elmp.cli", "train-bc", "--data", str(generated[0]), "--out", str(out),
                "--max-steps", "30", "--batch-size", "8", "--val-n", "0", "--lr", "1e-3",
                "--checkpoint-every", "1", "--threads", "1", "--quiet"]  # fmt: skip

    env = dict(os.environ, OMP_NUM_THREADS="1")
    ref = tmp_path / "ref.pt"
    subprocess.run(cmd(ref), env=env, check=True, capture_output=True, timeout=600)
    out = tmp_path / "k.pt"
    killed_at = killed_run(cmd(out), out, seed=7)
    a, b = load_checkpoint(str(ref)), load_checkpoint(str(out))
    assert b["step"] == 30 and killed_at < 30, killed_at  # really interrupted
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]  # no half-written file left


def test_network_sizes_over_the_preset(generated, tmp_path):
    """--network KEY=VALUE: a wider local network trains, its checkpoint records the sizes and loads
    as that network; unknown keys and bad values are named errors."""
    from elmp.policy.config import NetworkConfig, override_network
    from elmp.policy.presets import get_preset

    ck = train_bc(cfg(generated[0], tmp_path / "w.pt", max_steps=1, network=("decoder=48,32", "kp_hidden=24",
                                                                              "n_tokens=32"), **LOCAL))  # fmt: skip
    net = NetworkConfig.from_dict(ck["network"])
    assert net.decoder == (48, 32) and net.options.kp_hidden == 24 and net.options.n_tokens == 32
    loaded = load_policy(str(tmp_path / "w.pt")).net
    assert loaded.cfg.decoder == (48, 32) and loaded.opts.kp_hidden == 24
    base = get_preset("cpu").network("local")
    assert override_network(base, ()) == base
    for bad in ("decoder", "decoder=", "width=3", "decoder=0,4", "decoder=40", "n_tokens=1.5", "token_radius=-1"):
        with pytest.raises(InputError) as e:
            override_network(base, (bad,))
        assert e.value.field == "network"


def test_init_across_sizes_that_hold_no_weights(generated, tmp_path):
    """--init from a local network with another token count and neighbours (the same weights)
    starts from its weights; a network whose weights differ in shape is refused, naming --init."""
    first = train_bc(cfg(generated[0], tmp_path / "a.pt", max_steps=1, **LOCAL))
    again = train_bc(cfg(generated[0], tmp_path / "b.pt", max_steps=1, lr=1e-12, init=str(tmp_path / "a.pt"),
                         network=("n_tokens=24", "neighbours=2"), **LOCAL))  # fmt: skip
    for k, v in first["model"].items():
        torch.testing.assert_close(again["model"][k], v, rtol=0, atol=1e-9)
    with pytest.raises(InputError) as e:
        train_bc(cfg(generated[0], tmp_path / "c.pt", max_steps=1, init=str(tmp_path / "a.pt"),
                     network=("kp_hidden=24",), **LOCAL))  # fmt: skip
    assert e.value.field == "init"
    assert "kp_hidden: 64 there, 24 here" in str(e.value) and "--network" in str(e.value)  # (which size differs)


def test_init_widens_to_the_jacobian_head(generated, tmp_path):
    """--init from a local network, --network jacobian_head=true: the head's zero weights are added
    (the other weights start as they were), and the run trains them."""
    first = train_bc(cfg(generated[0], tmp_path / "a.pt", max_steps=1, **LOCAL))
    wide = train_bc(cfg(generated[0], tmp_path / "j.pt", max_steps=2, lr=1e-3, init=str(tmp_path / "a.pt"),
                        network=("jacobian_head=true",), **LOCAL))  # fmt: skip
    assert load_policy(str(tmp_path / "j.pt")).net.opts.jacobian_head
    assert set(wide["model"]) - set(first["model"]) == {"push.weight", "push.bias"}
    assert wide["model"]["push.weight"].abs().sum() > 0  # trained from zero


def test_init_keeps_the_sizes_of_its_network(generated, tmp_path):
    """--init without --network: the run builds the init's network (its sizes and heads), not the
    preset's, so fine-tuning the shipped model (which has the Jacobian head) needs no flags."""
    from elmp.policy.config import NetworkConfig

    sizes = ("decoder=48,32", "jacobian_head=true")
    first = train_bc(cfg(generated[0], tmp_path / "a.pt", max_steps=1, network=sizes, command="elmp train-bc", **LOCAL))
    again = train_bc(cfg(generated[0], tmp_path / "b.pt", max_steps=1, lr=1e-12, init=str(tmp_path / "a.pt"), **LOCAL))
    net = NetworkConfig.from_dict(again["network"])
    assert net == NetworkConfig.from_dict(first["network"]) and net.decoder == (48, 32) and net.options.jacobian_head
    # the lineage goes through the init: both runs' commands, oldest first
    from elmp.policy.checkpoint import lineage

    assert [(s["stage"], s["step"]) for s in lineage(again)] == [("bc", 1), ("bc", 1)]
    assert lineage(again)[0]["command"] == first["config"]["command"] is not None


def test_train_only_trains_those_parameters_alone(generated, tmp_path):
    """--train-only push.: a Jacobian head widened onto an --init network trains, every other
    weight stays as the init gave it; a prefix that names no parameter is refused, naming the field."""
    first = train_bc(cfg(generated[0], tmp_path / "a.pt", max_steps=1, **LOCAL))
    head = train_bc(cfg(generated[0], tmp_path / "h.pt", max_steps=3, lr=1e-3, init=str(tmp_path / "a.pt"),
                        network=("jacobian_head=true", "push_hidden=8", "push_scale=0.1"), train_only=("push.",),
                        **LOCAL))  # fmt: skip
    for k, v in first["model"].items():
        assert torch.equal(head["model"][k], v), k
    assert head["model"]["push.3.weight"].abs().sum() > 0  # (the head's last layer, trained from zero)
    with pytest.raises(InputError) as e:
        train_bc(cfg(generated[0], tmp_path / "x.pt", max_steps=1, train_only=("nothing.",), **LOCAL))
    assert e.value.field == "train_only" and "nothing." in str(e.value)
