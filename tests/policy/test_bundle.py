"""The policy as numpy arrays (elmp.policy.bundle): the shipped bundle is the shipped checkpoint's,
its encoding and step equal the torch policy's, the hybrid plans the same with it, and a cold
``elmp plan`` runs without importing torch."""

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from elmp.checkpoints import shipped_path
from elmp.policy import bundle
from elmp.policy.checkpoint import load_checkpoint, load_policy
from elmp.policy.fast import NumpyStep
from elmp.policy.observation import stack_statics
from elmp.problems.sampling import sample_problems


@pytest.fixture(scope="module")
def policies():
    path = shipped_path()
    return load_policy(path), bundle.load_bundle(path)


def test_the_shipped_bundle_is_the_shipped_checkpoints(policies):
    torch_policy, np_policy = policies
    assert np_policy is not None, "elmp-cpu.npz missing or stale: elmp ship (or numpy_policy_of) writes it"
    assert np_policy.info["source"] == bundle.file_digest(shipped_path())
    ck = load_checkpoint(shipped_path())
    assert np_policy.info["stage"] == ck["stage"] and np_policy.info["step"] == ck["step"]
    # the bundle's arrays are those this code makes from the checkpoint (the same packing)
    made = bundle.bundle_arrays(torch_policy, {**bundle.bundle_info(ck), "source": np_policy.info["source"]})
    with np.load(bundle.beside_path(shipped_path())) as z:
        assert sorted(z.files) == sorted(made)
        for k in made:  # (copies of the weights; the gripper's points come through FK: to rounding)
            if k == "meta":
                assert bytes(z[k]) == bytes(made[k])
            else:
                np.testing.assert_allclose(z[k], made[k], atol=1e-9, rtol=0, err_msg=k)


def test_a_bundle_is_used_only_for_its_own_file(tmp_path, policies):
    torch_policy, _ = policies
    ck = load_checkpoint(shipped_path())
    other = tmp_path / "other.pt"
    other.write_bytes(open(shipped_path(), "rb").read() + b"\0")  # (another file: another digest)
    beside = bundle.beside_path(shipped_path())
    (tmp_path / "other.npz").write_bytes(open(beside, "rb").read())  # the shipped bundle, beside the wrong file
    assert bundle.load_bundle(str(other)) is None  # (the bundle beside it is another file's)
    got = bundle.numpy_policy_of(torch_policy, str(other), ck, str(tmp_path / "other.npz"))
    assert got.info["source"] == bundle.file_digest(str(other))
    assert bundle.load_bundle(str(other)).info["source"] == bundle.file_digest(str(other))


def test_the_numpy_encoding_and_step_equal_the_torch_policys(policies):
    torch_policy, np_policy = policies
    problems = sample_problems("cubby", 2, seed=11) + sample_problems("tabletop", 1, seed=12, tool="none")
    rows = []
    for i, p in enumerate(problems):
        st = torch_policy.builder.statics(dataclasses.replace(p, goal_configuration=tuple(p.start)),
                                          np.random.default_rng(i))  # fmt: skip
        rows.append(st)
    with torch.no_grad():
        ctx_t = torch_policy.context(stack_statics(rows))
    ctx_n = np_policy.context(rows)
    for k in ("token_xyz", "token_feat", "scene_feat", "tool_feat", "goal_norm"):
        np.testing.assert_allclose(ctx_n[k], ctx_t[k].numpy(), atol=2e-5, rtol=1e-5, err_msg=k)
    q = np.stack([p.start for p in problems]).astype(np.float32) + 0.1
    F = torch_policy.model.frames(torch.as_tensor(q)).numpy()
    with torch.no_grad():
        want = torch_policy.step(torch.as_tensor(q), torch.as_tensor(F), ctx_t).numpy()
    got = NumpyStep(np_policy, ctx_n)(q, F)
    assert np.abs(want).max() > 1e-3
    np.testing.assert_allclose(got, want, atol=2e-5, rtol=0)


def test_the_hybrid_plans_the_same_with_the_numpy_policy(policies):
    from elmp.planning.hybrid import HybridPlanner

    problems = sample_problems("tabletop", 2, seed=13) + sample_problems("cubby", 1, seed=14)
    fast = HybridPlanner(shipped_path())
    slow = HybridPlanner(load_checkpoint(shipped_path()))  # (a checkpoint dict: the torch policy)
    assert fast._numpy is not None and slow._numpy is None
    for a, b in zip(fast.plan_many(problems), slow.plan_many(problems)):
        assert a.extras["status"] == b.extras["status"] and a.extras.get("stage") == b.extras.get("stage")
        qa, qb = np.asarray(a.configurations), np.asarray(b.configurations)
        assert qa.shape == qb.shape
        if a.extras.get("stage") == "policy":
            np.testing.assert_allclose(qa, qb, atol=1e-3)


@pytest.mark.parametrize("planner", ["hybrid", "rrtconnect"])
def test_a_cold_plan_never_imports_torch(tmp_path, planner):
    """elmp plan on one problem, the hybrid with the shipped model (its policy stage) and
    RRTConnect (the hybrid's fallback: goals by IK, near-contact checks): torch is never imported
    (an import hook refuses it), and the answer is a verified success."""
    from elmp.problems.io import save_problems

    p = sample_problems("tabletop", 1, seed=15)[0]
    probs = tmp_path / "one.json"
    save_problems([p], str(probs))
    out = tmp_path / "out.json"
    code = (
        "import sys, runpy\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch' or name.startswith('torch.'):\n"
        "            raise ImportError('torch was imported')\n"
        "sys.meta_path.insert(0, Block())\n"
        f"sys.argv = ['elmp', 'plan', '--planner', {planner!r}, '--problems', {str(probs)!r}, '--out', {str(out)!r}]\n"
        "runpy.run_module('elmp', run_name='__main__')\n"
    )
    env = {**os.environ, "ELMP_DEBUG": "1"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    import json

    traj = json.loads(out.read_text())
    first = traj["trajectories"][0] if "trajectories" in traj else traj
    assert first["success"] is True


def test_bundles_with_and_without_the_jacobian_head(tmp_path, policies):
    """The shipped network has the Jacobian head and its bundle holds it (its step: the test
    above); the same network without the head (its push dropped) makes a bundle without those
    arrays, read back as a network without the head, whose numpy step equals its torch step."""
    from elmp.policy.config import NetworkConfig
    from elmp.policy.fast import JACOBIAN_KEYS
    from elmp.policy.networks import build_network

    torch_policy, np_policy = policies
    assert torch_policy.net.opts.jacobian_head and np_policy.weights["jac"]
    ck = load_checkpoint(shipped_path())
    cfg = NetworkConfig.from_dict(ck["network"]).with_options(jacobian_head=False, push_normal=False, **NO_LOOK)
    net = build_network(cfg, torch_policy.builder)
    net.load_state_dict({k: v for k, v in ck["model"].items() if not k.startswith(("push.", "look"))})
    path = tmp_path / "plain.pt"
    torch.save({**ck, "network": cfg.to_dict(), "model": net.state_dict()}, path)
    plain = load_policy(str(path))
    made = bundle.numpy_policy_of(plain, str(path), load_checkpoint(str(path)), str(tmp_path / "plain.npz"))
    with np.load(tmp_path / "plain.npz") as z:
        assert not set(JACOBIAN_KEYS) & set(z.files)
    assert not made.weights["jac"] and not bundle.load_bundle(str(path)).weights["jac"]
    problems = sample_problems("dresser", 2, seed=13) + sample_problems("tabletop", 1, seed=14, tool="none")
    rows = [plain.builder.statics(p, np.random.default_rng(i)) for i, p in enumerate(problems)]
    q = np.stack([p.start for p in problems]).astype(np.float32) + 0.1
    F = plain.model.frames(torch.as_tensor(q)).numpy()
    with torch.no_grad():
        want = plain.step(torch.as_tensor(q), torch.as_tensor(F), plain.context(stack_statics(rows))).numpy()
        full = torch_policy.step(torch.as_tensor(q), torch.as_tensor(F), torch_policy.context(stack_statics(rows)))
    assert np.abs(want - full.numpy()).max() > 1e-4  # (the shipped head acts)
    np.testing.assert_allclose(NumpyStep(made, made.context(rows))(q, F), want, atol=2e-5, rtol=0)


#: the shipped network's options turned off where a test builds a network without them
NO_LOOK = {"lookahead": False, "lookahead_target": False, "lookahead_steps": 1}
BASE = {"exact_clearance": False, "push_normal": False, **NO_LOOK}

#: the heads of test_a_bundle_with_an_mlp_push: an MLP push; with exact clearance and the normal push;
#: and the look-ahead (twice, reading the target); the look-ahead beside a linear push (each over BASE)
BUNDLE_HEADS = {
    "mlp": {"push_hidden": 24},
    "exact_normal": {"push_hidden": 24, "exact_clearance": True, "push_normal": True},
    "lookahead": {"push_hidden": 24, "exact_clearance": True, "push_normal": True, "lookahead": True,
                  "lookahead_target": True, "lookahead_steps": 2},
    "lookahead_linear": {"push_hidden": 0, "exact_clearance": True, "lookahead": True},
}  # fmt: skip


@pytest.mark.parametrize("head", list(BUNDLE_HEADS))
def test_a_bundle_with_an_mlp_push(tmp_path, policies, head):
    """A network whose Jacobian head is an MLP push with a scale (``push_hidden``, ``push_scale``;
    ``exact_normal``: with exact clearance and the normal push; ``lookahead``: and the look-ahead
    at q + Δq, twice, reading the target; ``lookahead_linear``: the look-ahead beside a linear
    push): its bundle records them and packs the MLPs (and the exact map, the look-ahead's
    embedding), and the numpy step read back from it — its context made without torch, the tokens'
    cells included — equals the torch step (the head acting, at a scale not 1; the look-ahead
    acting, and its count honoured: the bundle read with one look equals the torch network with
    one). A look-ahead bundle is of the format a reader before it rejects."""
    import copy

    from elmp.policy.config import NetworkConfig
    from elmp.policy.networks import Policy, build_network

    opts = BUNDLE_HEADS[head]
    push_h, look = opts["push_hidden"] > 0, opts.get("lookahead", False)
    torch_policy, _ = policies
    ck = load_checkpoint(shipped_path())
    cfg = NetworkConfig.from_dict(ck["network"]).with_options(jacobian_head=True, push_scale=0.3, **{**BASE, **opts})
    torch.manual_seed(5)
    net = build_network(cfg, torch_policy.builder)
    net.load_state_dict({k: v for k, v in ck["model"].items() if not k.startswith(("push.", "look"))},
                        strict=False)  # fmt: skip
    last = net.push[-1] if push_h else net.push
    with torch.no_grad():
        last.weight.normal_(std=0.02 if push_h else 0.002)  # (the linear push reads the 16 features)
        last.bias.normal_(std=0.02)
        if cfg.options.exact_clearance:
            net.exact_proj.weight.normal_(std=0.05)
        if look:
            net.look_embed.normal_(std=0.5)
            net.look[-1].weight.normal_(std=0.05)
            net.look[-1].bias.normal_(std=0.02)
    path = tmp_path / "mlp.pt"
    torch.save({**ck, "network": cfg.to_dict(), "model": net.state_dict()}, path)
    policy = load_policy(str(path))
    made = bundle.numpy_policy_of(policy, str(path), load_checkpoint(str(path)), str(tmp_path / "mlp.npz"))
    read = bundle.load_bundle(str(path))
    assert read.weights["push_h"] == push_h and read.weights["push_scale"] == np.float32(0.3)
    assert read.weights["exact"] == cfg.options.exact_clearance
    assert read.weights["push_normal"] == cfg.options.push_normal
    assert read.weights["look"] == look and read.weights["look_target"] == cfg.options.lookahead_target
    assert read.weights["look_n"] == (cfg.options.lookahead_steps if look else 0)
    assert len(read.weights["mlps"][0]) == 4 + push_h + look  # (the step's four stacks, the push, the look)
    with np.load(tmp_path / "mlp.npz") as z:
        fmt = json.loads(bytes(z["meta"]).decode())["format"]
    assert fmt == (bundle.LOOK_FORMAT if look else bundle.FORMAT)
    problems = sample_problems("cubby", 2, seed=15) + sample_problems("tabletop", 1, seed=16, tool="none")
    rows = [policy.builder.statics(p, np.random.default_rng(i)) for i, p in enumerate(problems)]
    q = np.stack([p.start for p in problems]).astype(np.float32) + 0.1
    F = policy.model.frames(torch.as_tensor(q)).numpy()
    qt, Ft = torch.as_tensor(q), torch.as_tensor(F)
    with torch.no_grad():
        ctx = policy.context(stack_statics(rows))
        want = policy.step(qt, Ft, ctx).numpy()
        plast = policy.net.push[-1] if push_h else policy.net.push
        saved = plast.weight.clone(), plast.bias.clone()
        plast.weight.zero_(), plast.bias.zero_()
        without = policy.step(qt, Ft, ctx).numpy()
        plast.weight.copy_(saved[0]), plast.bias.copy_(saved[1])
        if look:
            lw = policy.net.look[-1]
            saved = lw.weight.clone(), lw.bias.clone()
            lw.weight.zero_(), lw.bias.zero_()
            unlooked = policy.step(qt, Ft, ctx).numpy()
            lw.weight.copy_(saved[0]), lw.bias.copy_(saved[1])
            assert np.abs(unlooked - want).max() > 1e-3  # (the look-ahead acts)
    assert np.abs(want - without).max() > 1e-3  # (the push acts)
    for p in (made, read):
        np.testing.assert_allclose(NumpyStep(p, p.context(rows))(q, F), want, atol=2e-5, rtol=0)
    if look and cfg.options.lookahead_steps > 1:  # the count is honoured: one look is another step
        one_cfg = cfg.with_options(lookahead_steps=1)
        one = build_network(one_cfg, policy.builder)
        one.load_state_dict(policy.net.state_dict())
        with torch.no_grad():
            want1 = Policy(one, policy.builder).step(qt, Ft, ctx).numpy()
        assert np.abs(want1 - want).max() > 1e-4
        read1 = copy.copy(read)
        read1.weights = {**read.weights, "look_n": 1}
        np.testing.assert_allclose(NumpyStep(read1, read1.context(rows))(q, F), want1, atol=2e-5, rtol=0)


def test_the_numpy_token_cells_are_the_tensor_ones():
    """The bundle's context makes each token's Voronoi cell without torch: the same cells as
    :func:`elmp.policy.local.token_cells` on benchmark scenes' clouds."""
    from elmp.policy.fast import token_cells_np
    from elmp.policy.local import token_cells

    problems = sample_problems("cubby", 2, seed=17) + sample_problems("bin", 1, seed=18)
    clouds = np.stack([p.scene.sample_surface(2048, np.random.default_rng(i)) for i, p in enumerate(problems)])
    clouds = clouds.astype(np.float32)
    want = token_cells(torch.as_tensor(clouds), 256).numpy()
    got = token_cells_np(clouds, 256)
    assert got.shape == want.shape
    same = (np.sort(got, -1) == np.sort(want, -1)).all(-1)  # (a cell's points, whatever the padding)
    assert same.mean() > 0.99  # (a point equidistant to two tokens to rounding may fall in either)
