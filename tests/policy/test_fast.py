"""The ``local`` network's numpy step (:mod:`elmp.policy.fast`) against the tensor step it
mirrors: the same Δq to float32 rounding, batch of one and several, with and without a tool; the
rollout with it equals the rollout without; the layers it interprets equal torch's."""

import dataclasses

import numpy as np
import pytest
import torch

from elmp.policy.fast import NumpyStep, _gather, _mlp, pack_mlps, supports
from elmp.policy.networks import Policy, build_network
from elmp.policy.observation import ObservationBuilder, stack_statics
from elmp.policy.pointnet2 import mlp
from elmp.policy.presets import get_preset
from elmp.problems.sampling import sample_problems

TINY = get_preset("tiny")
LOCAL = dataclasses.replace(TINY.network("local"), goal_q=True).with_options(
    n_tokens=32, token_k=8, token_radius=0.5, token_channels=(8, 16), kp_hidden=16, kp_out=4, n_tool_keypoints=8,
    neighbours=4,
)  # fmt: skip


@pytest.fixture(scope="module")
def model32(model):
    return model.to(torch.float32)  # (the dtype a policy plans in)


#: the step's variants: no head, the linear Jacobian head, its MLP push (scaled)
HEADS = {"tokens": {}, "jacobian_head": {"jacobian_head": True},
         "push_mlp": {"jacobian_head": True, "push_hidden": 32, "push_scale": 0.5},
         "exact_normal": {"exact_clearance": True, "jacobian_head": True, "push_hidden": 32, "push_scale": 0.5,
                          "push_normal": True},
         "lookahead": {"exact_clearance": True, "jacobian_head": True, "push_hidden": 32, "push_scale": 0.5,
                       "push_normal": True, "lookahead": True, "lookahead_target": True, "lookahead_steps": 2},
         "lookahead_linear": {"exact_clearance": True, "jacobian_head": True, "lookahead": True}}  # fmt: skip


@pytest.fixture(scope="module", params=list(HEADS))
def setup(model32, request):
    torch.manual_seed(0)
    builder = ObservationBuilder(model32, TINY.observation, goal_q=True)
    net = build_network(LOCAL.with_options(**HEADS[request.param]), builder).eval()
    with torch.no_grad():  # (a fresh network's embeddings and push start at zero: make every term act)
        net.kp_embed.normal_(std=0.5)
        if net.opts.exact_clearance:  # (small: the nearest point switches discontinuously, as the projection's)
            net.exact_proj.weight.normal_(std=0.05)
            net.exact_proj.bias.normal_(std=0.01)
        if net.opts.jacobian_head:
            last = net.push if net.opts.push_hidden == 0 else net.push[-1]
            last.weight.normal_(std=0.01)  # (a push of the size of a step: larger ones throw the
            last.bias.normal_(std=0.01)  # arm to its limits, where rounding splits the two rollouts)
        if net.opts.lookahead:  # (as the push: a look-ahead of a step's size, whatever its scale)
            net.look_embed.normal_(std=0.5)
            net.look[-1].weight.normal_(std=0.005 / net.opts.push_scale)
            net.look[-1].bias.normal_(std=0.005 / net.opts.push_scale)
    problems = sample_problems("cubby", 2, seed=3) + sample_problems("tabletop", 1, seed=4, tool="none")
    st = stack_statics([builder.statics(p, np.random.default_rng(i)) for i, p in enumerate(problems)])
    return Policy(net, builder), problems, st


def test_the_numpy_step_equals_the_tensor_step(setup):
    policy, problems, st = setup
    g = torch.Generator().manual_seed(1)
    q = torch.as_tensor(np.stack([p.start for p in problems]), dtype=torch.float32)
    q = q + 0.2 * torch.randn(q.shape, generator=g)
    with torch.no_grad():
        ctx = policy.context(st)
        frames = policy.model.frames(q)
        want = policy.step(q, frames, ctx).numpy()
        got = NumpyStep(policy, ctx)(q.numpy(), frames.numpy())
        assert np.abs(want).max() > 1e-3  # (a step that does something)
        if policy.net.opts.lookahead:  # (and a look-ahead that acts in it)
            saved = policy.net.look[-1].bias.clone()
            policy.net.look[-1].bias.add_(1.0)
            assert np.abs(policy.step(q, frames, ctx).numpy() - want).max() > 1e-3
            policy.net.look[-1].bias.copy_(saved)
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)
        for b in range(len(problems)):  # one row at a time: the single-row matrix products
            one = {k: v[b : b + 1] for k, v in st.items()}
            c1 = policy.context(one)
            np.testing.assert_allclose(NumpyStep(policy, c1)(q[b : b + 1].numpy(), frames[b : b + 1].numpy()),
                                       want[b : b + 1], atol=1e-5, rtol=0)  # fmt: skip


def test_the_gather_is_the_k_nearest_tokens_max(setup):
    rng = np.random.default_rng(2)
    kp = rng.normal(size=(9, 3)).astype(np.float32)
    rad = rng.uniform(0, 0.1, 9).astype(np.float32)
    tx = rng.normal(size=(30, 3)).astype(np.float32)
    tf = rng.normal(size=(30, 5)).astype(np.float32)
    w = rng.normal(size=5).astype(np.float32)
    h, cmin, nbr = _gather(kp, rad, tx, tf, w, 4)
    d = np.linalg.norm(tx[None] - kp[:, None], axis=-1)  # (9, 30)
    near = np.argsort(d, 1)[:, :4]
    np.testing.assert_array_equal(np.sort(nbr, 1), np.sort(near, 1))  # (the tokens themselves)
    clear = np.take_along_axis(d, near, 1) - rad[:, None]
    want = (tf[near] + clear[..., None] * w).max(1)
    np.testing.assert_allclose(h, want, atol=1e-5)
    np.testing.assert_allclose(cmin, clear.min(1), atol=1e-6)


@pytest.mark.parametrize("rows", [1, 5])
def test_the_packed_mlps_equal_the_modules(rows):
    torch.manual_seed(3)
    a = torch.nn.Sequential(mlp([12, 32, 16], norm="group", groups=4), torch.nn.Linear(16, 3)).eval()
    b = mlp([3, 8, 8])  # (a second stack: its ops and weights after the first's)
    packed = pack_mlps([a, b])
    ranges, rest = packed[0], packed[1:]
    x = torch.randn(rows, 12)
    with torch.no_grad():
        ya = _mlp(x.numpy(), ranges[0, 0], ranges[0, 1], *rest)
        np.testing.assert_allclose(ya, a(x).numpy(), atol=1e-5, rtol=0)
        np.testing.assert_allclose(_mlp(ya, ranges[1, 0], ranges[1, 1], *rest), b(a(x)).numpy(), atol=1e-5, rtol=0)
    with pytest.raises(TypeError, match="Dropout"):
        pack_mlps([torch.nn.Sequential(torch.nn.Dropout())])


def test_which_networks_have_a_numpy_step(setup, model32):
    policy, _, _ = setup
    assert supports(policy.net)
    assert not supports(policy.net.double())  # float64: the tensor step
    policy.net.float()
    builder = ObservationBuilder(model32, TINY.observation, goal_q=True)
    assert supports(build_network(LOCAL.with_options(exact_clearance=True), builder))
    assert supports(build_network(LOCAL.with_options(jacobian_head=True), builder))
    look = LOCAL.with_options(jacobian_head=True, exact_clearance=True, lookahead=True)
    assert supports(build_network(look, builder))
    assert not supports(build_network(TINY.network("elmp"), builder))


@pytest.mark.parametrize("helped", [False, True], ids=["network-alone", "projection-homing"])
def test_the_rollout_with_the_numpy_step_equals_the_one_without(setup, helped):
    """To float32 rounding for the network alone; with the projection, a nearest cloud point may
    switch between two rounding-close configurations, so there to 1e-3 rad over 12 steps (1e-2 for
    a network that itself looks up each keypoint's nearest cloud point: a second such switch)."""
    from elmp.policy.config import ClearanceConfig, HomingConfig
    from elmp.policy.rollout import rollout

    policy, problems, st = setup
    kw = dict(max_steps=12, seed=0, statics=st, stall=(4, 1e-3, 0.05))
    if helped:
        kw.update(clearance=ClearanceConfig(cloud_points=512), homing=HomingConfig())
    a = rollout(policy.net, policy.builder, problems, numpy_step=True, **kw)
    b = rollout(policy.net, policy.builder, problems, numpy_step=False, **kw)
    for ca, cb in zip(a.configurations, b.configurations):
        assert len(ca) == len(cb) > 1
        tol = (1e-2 if policy.net.opts.exact_clearance else 1e-3) if helped else 1e-5
        np.testing.assert_allclose(ca, cb, atol=tol, rtol=0)
    np.testing.assert_array_equal(a.reached, b.reached)


def test_a_changed_network_is_repacked(setup):
    """The packed weights are kept per network while its tensors are unchanged; an in-place update
    (what an optimizer step or load_state_dict does) makes the next NumpyStep copy them again."""
    policy, problems, st = setup
    net = policy.net
    q = torch.as_tensor(np.stack([p.start for p in problems]), dtype=torch.float32)
    saved = {k: v.clone() for k, v in net.state_dict().items()}
    try:
        with torch.no_grad():
            ctx = policy.context(st)
            frames = policy.model.frames(q)
            first = NumpyStep(policy, ctx)
            assert NumpyStep(policy, ctx).mlps is first.mlps  # (kept: not copied again)
            net.decoder[-1].bias.add_(0.5)  # in place, as an optimizer steps
            ctx = policy.context(st)
            want = policy.step(q, frames, ctx).numpy()
            again = NumpyStep(policy, ctx)
            assert again.mlps is not first.mlps
            np.testing.assert_allclose(again(q.numpy(), frames.numpy()), want, atol=1e-5, rtol=0)
    finally:
        net.load_state_dict(saved)
