"""The ``local`` network: shapes, its gather against a naive one, its gradient in q (finite
differences, float64), and that encoding once then stepping equals encoding at every step."""

import dataclasses

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.policy.config import PointNetOptions
from elmp.policy.local import (
    flat_gather,
    jacobian_transpose,
    joint_map,
    nearest_points,
    nearest_tokens,
    token_cells,
    widen_state,
    widens,
)
from elmp.policy.networks import NetworkConfig, Policy, build_network
from elmp.policy.observation import ObservationBuilder, stack_statics
from elmp.policy.presets import get_preset
from elmp.problems.sampling import sample_problems

TINY = get_preset("tiny")
LOCAL = dataclasses.replace(TINY.network("local"), goal_q=True).with_options(
    n_tokens=32, token_k=8, token_radius=0.5, token_channels=(8, 16), kp_hidden=16, kp_out=4, n_tool_keypoints=8,
    neighbours=4,
)  # fmt: skip


def _problems_statics(builder):
    problems = sample_problems("cubby", 2, seed=3) + sample_problems("tabletop", 1, seed=4, tool="none")
    st = stack_statics([builder.statics(p, np.random.default_rng(i)) for i, p in enumerate(problems)])
    st = {k: (v.double() if v.is_floating_point() else v) for k, v in st.items()}
    return problems, st


#: the network's variants the tests run over (the options each turns on)
VARIANTS = {"tokens": {}, "exact_clearance": {"exact_clearance": True}, "jacobian_head": {"jacobian_head": True},
            "push_mlp": {"jacobian_head": True, "push_hidden": 16, "push_scale": 0.5},
            "push_normal": {"jacobian_head": True, "push_hidden": 16, "push_scale": 0.5, "push_normal": True,
                            "exact_clearance": True},
            "lookahead": {"jacobian_head": True, "push_hidden": 16, "push_scale": 0.5, "push_normal": True,
                          "exact_clearance": True, "lookahead": True},
            "lookahead_target": {"jacobian_head": True, "push_hidden": 16, "push_scale": 0.5, "push_normal": True,
                                 "exact_clearance": True, "lookahead": True, "lookahead_target": True}}  # fmt: skip


@pytest.fixture(scope="module", params=list(VARIANTS))
def setup(model, request):
    torch.manual_seed(0)
    builder = ObservationBuilder(model, TINY.observation, goal_q=True)
    net = build_network(LOCAL.with_options(**VARIANTS[request.param]), builder).double()
    # the widening options start at zero (widen_state); the tests need them to act
    if net.opts.exact_clearance:
        torch.nn.init.normal_(net.exact_proj.weight, std=0.5)
    if net.opts.jacobian_head:
        last = net.push if net.opts.push_hidden == 0 else net.push[-1]
        torch.nn.init.normal_(last.weight, std=0.5)
        torch.nn.init.normal_(last.bias, std=0.5)
    if net.opts.lookahead:
        torch.nn.init.normal_(net.look[-1].weight, std=0.5)
        torch.nn.init.normal_(net.look_embed, std=0.5)
    problems, st = _problems_statics(builder)
    q = torch.as_tensor(np.stack([p.start for p in problems]), dtype=torch.float64)
    return Policy(net, builder), st, q


def test_flat_gather_equals_indexing():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 10, 5, generator=g)
    idx = torch.randint(0, 10, (4, 6, 2), generator=g)
    rows = torch.tensor([2, 0, 0, 1])
    out = flat_gather(x, idx, rows)
    for b in range(4):
        assert torch.equal(out[b], x[rows[b]][idx[b]])
    assert torch.equal(flat_gather(x, idx[:3]), torch.stack([x[b][idx[b]] for b in range(3)]))


def test_nearest_tokens_are_the_nearest():
    g = torch.Generator().manual_seed(1)
    keys, toks = torch.randn(2, 5, 3, generator=g), torch.randn(2, 40, 3, generator=g)
    idx = nearest_tokens(keys, toks, 3)
    d = torch.cdist(keys, toks)
    for b in range(2):
        for i in range(5):
            assert set(idx[b, i].tolist()) == set(d[b, i].argsort()[:3].tolist())


def test_token_cells_partition_the_cloud():
    g = torch.Generator().manual_seed(4)
    pts = torch.randn(2, 60, 3, generator=g)
    cells = token_cells(pts, 8)
    d = torch.cdist(pts, pts[:, :8])
    for r in range(2):
        for t in range(8):
            members = set(cells[r, t].tolist())
            owned = {i for i in range(60) if d[r, i].argmin() == t} | {t}
            assert members == owned


def test_nearest_points_match_a_whole_cloud_search(model):
    """Against brute force on real scenes: at least 99 % exact for keypoints within 3 cm of the
    cloud (the APG hinge's ε), a miss by under 5 mm, and 99 % exact within 10 cm (measured with
    4 tokens: 249 / 250 within 3 cm, the miss 2.5 mm; 1169 / 1176 within 10 cm)."""
    builder = ObservationBuilder(model, get_preset("cpu").observation, goal_q=True)
    net = build_network(dataclasses.replace(get_preset("cpu").network("local"), goal_q=True), builder)
    problems = sample_problems("cubby", 3, seed=1) + sample_problems("dresser", 3, seed=2)
    st = stack_statics([builder.statics(p, np.random.default_rng(i)) for i, p in enumerate(problems)])
    scene = st["scene"].float()
    cells = token_cells(scene, net.cfg.options.n_tokens)
    q0 = torch.as_tensor(np.stack([p.start for p in problems]), dtype=torch.float32)
    g = torch.Generator().manual_seed(0)
    rows = torch.tensor([0, 1, 2, 3, 4, 5, 5, 0])
    n_near, n_mid, n_mid_exact, n_near_exact, near_err = 0, 0, 0, 0, 0.0
    for _ in range(10):
        q = q0[rows] + 0.2 * torch.randn(len(rows), 7, generator=g)
        kp = net.keypoints(model.frames(q.to(model.dtype)), {"tool_tcp": st["tool_tcp"][rows]})[0].float()
        tok = nearest_tokens(kp, scene[:, : net.cfg.options.n_tokens].index_select(0, rows), net.cfg.options.neighbours)
        got = flat_gather(scene, nearest_points(kp, scene, cells, tok, rows)[..., None], rows)[:, :, 0]
        d_got = (got - kp).norm(dim=-1)
        d_all = (kp[:, :, None] - scene.index_select(0, rows)[:, None]).norm(dim=-1).amin(-1)  # no mm shortcut
        near, mid = d_all < 0.03, d_all < 0.10
        n_near += int(near.sum())
        n_mid, n_mid_exact = n_mid + int(mid.sum()), n_mid_exact + int(((d_got - d_all).abs() < 1e-6)[mid].sum())
        n_near_exact += int(((d_got - d_all).abs() < 1e-6)[near].sum())
        near_err = max(near_err, float((d_got - d_all)[near].max()) if near.any() else 0.0)
        assert (d_got >= d_all - 1e-6).all()  # never nearer than the true nearest
    assert n_near > 100  # the check saw contact-range keypoints
    assert n_near_exact >= 0.99 * n_near and near_err < 0.005
    assert n_mid_exact >= 0.99 * n_mid


@pytest.mark.parametrize(
    "variant", ["exact_clearance", "jacobian_head", "push_mlp", "push_normal", "lookahead", "lookahead_target"]
)
def test_widening_keeps_the_actions(model, variant):
    """--exact-clearance (or jacobian_head=true, with any push sizes) --init from a network without
    it: the same actions before any training."""
    torch.manual_seed(0)
    builder = ObservationBuilder(model, TINY.observation, goal_q=True)
    narrow = build_network(LOCAL, builder).double()
    wide = build_network(LOCAL.with_options(**VARIANTS[variant]), builder).double()
    assert widens(narrow.cfg, wide.cfg) and not widens(wide.cfg, narrow.cfg)
    assert not widens(narrow.cfg, LOCAL.with_options(**VARIANTS[variant], kp_out=8))  # a real change is not one
    if variant == "push_mlp":  # a head of other sizes is a change of the head, not a widening
        assert not widens(LOCAL.with_options(jacobian_head=True), wide.cfg)
        assert not widens(narrow.cfg, LOCAL.with_options(push_hidden=16))  # (sizes of a head it does not get)
    wide.load_state_dict(widen_state(narrow.state_dict(), wide))
    problems, st = _problems_statics(builder)
    q = torch.as_tensor(np.stack([p.start for p in problems]), dtype=torch.float64)
    a, b = Policy(narrow, builder), Policy(wide, builder)
    frames = model.frames(q)
    assert torch.equal(a.step(q, frames, a.context(st)), b.step(q, frames, b.context(st)))
    with pytest.raises(ValueError, match="not a widening"):
        widen_state(wide.state_dict(), narrow)


def test_more_tool_keypoints_keep_the_actions(model):
    """--network n_tool_keypoints=N --init from a network with fewer (here 8 -> 16, the tiny
    preset's tool points; with the Jacobian head turned on at the same time): the same actions
    before any training, and the new keypoints do act once their weights move."""
    torch.manual_seed(0)
    builder = ObservationBuilder(model, TINY.observation, goal_q=True)
    narrow = build_network(LOCAL.with_options(n_tool_keypoints=8), builder).double()
    wide_cfg = LOCAL.with_options(n_tool_keypoints=16, jacobian_head=True, push_hidden=16, push_scale=0.5)
    wide = build_network(wide_cfg, builder).double()
    assert wide.n_kp == narrow.n_kp + 8
    more = narrow.cfg.with_options(n_tool_keypoints=12)
    assert widens(narrow.cfg, wide.cfg) and widens(narrow.cfg, more) and not widens(more, narrow.cfg)
    with torch.no_grad():  # (a trained network's embeddings are not zero)
        narrow.kp_embed.normal_(std=0.5)
    wide.load_state_dict(widen_state(narrow.state_dict(), wide))
    problems, st = _problems_statics(builder)
    q = torch.as_tensor(np.stack([p.start for p in problems]), dtype=torch.float64)
    a, b = Policy(narrow, builder), Policy(wide, builder)
    frames = model.frames(q)
    want = a.step(q, frames, a.context(st))
    torch.testing.assert_close(b.step(q, frames, b.context(st)), want, atol=1e-12, rtol=0)
    with torch.no_grad():  # the new keypoints' decoder columns: the step now depends on them
        C = wide.opts.kp_out
        wide.decoder[0][0].weight[:, narrow.n_kp * C : wide.n_kp * C].normal_(std=0.5)
    assert (b.step(q, frames, b.context(st)) - want).abs().max() > 1e-4


def test_shapes_and_keypoints(setup, model):
    policy, st, q = setup
    ctx = policy.context(st)
    assert ctx["token_xyz"].shape == (3, LOCAL.options.n_tokens, 3)
    assert ctx["token_feat"].shape == (3, LOCAL.options.n_tokens, LOCAL.options.kp_hidden)
    frames = model.frames(q)
    delta = policy.step(q, frames, ctx)
    assert delta.shape == (3, 7) and torch.isfinite(delta).all()
    kp, r = policy.net.keypoints(frames, ctx)
    n_arm = int((~model.static_spheres).sum())
    assert kp.shape == (3, n_arm + LOCAL.options.n_tool_keypoints, 3)
    # the arm keypoints are the moving collision spheres' centres
    centres = model.robot_sphere_centres(frames)[:, ~model.static_spheres]
    assert torch.allclose(kp[:, :n_arm], centres) and torch.all(r[:, n_arm:] == 0)


def test_gradient_reaches_every_parameter(setup, model):
    policy, st, q = setup
    ctx = policy.context(st)
    policy.step(q, model.frames(q), ctx).square().sum().backward()
    for name, p in policy.net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, f"no gradient reaches {name}"
    policy.net.zero_grad()


def test_encoding_once_equals_encoding_every_step(setup, model):
    policy, st, q = setup
    ctx = policy.context(st)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = q + torch.as_tensor(rng.normal(0, 0.05, q.shape))
        frames = model.frames(q)
        assert torch.equal(policy.step(q, frames, ctx), policy.step(q, frames, policy.context(st)))


def test_rows_select_the_context_of_each_sample(setup, model):
    """BC's trajectory batches: samples pointing at context rows == one context row per sample."""
    policy, st, q = setup
    rows = torch.tensor([0, 0, 2, 1, 2])
    qs = q[rows] + 0.01
    frames = model.frames(qs)
    a = policy.step(qs, frames, policy.context(st), rows)
    b = policy.step(qs, frames, policy.context({k: v[rows] for k, v in st.items()}))
    assert torch.allclose(a, b, atol=1e-12)


def test_gradient_in_q_matches_finite_differences(setup, model):
    policy, st, q = setup
    ctx = policy.context(st)
    q = q.clone().requires_grad_(True)
    w = torch.randn(3, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(2))

    def f(x):
        return (policy.step(x, model.frames(x), ctx) * w).sum()

    f(q).backward()
    eps = 1e-6
    num = torch.zeros_like(q)
    with torch.no_grad():
        for b in range(3):
            for j in range(7):
                e = torch.zeros_like(q)
                e[b, j] = eps
                num[b, j] = (f(q + e) - f(q - e)) / (2 * eps)
    # nearest-token indices are piecewise constant; a small step stays inside one piece
    assert torch.allclose(q.grad, num, rtol=1e-4, atol=1e-7), (q.grad - num).abs().max()


def test_config_round_trip():
    d = LOCAL.to_dict()
    assert NetworkConfig.from_dict(d) == LOCAL
    flat = {**{k: v for k, v in d.items() if k != "options"}, **d["options"], "sa3": [8, 8]}  # the older flat form
    assert NetworkConfig.from_dict(flat) == LOCAL  # (its other kinds' fields dropped)
    old = {k: v for k, v in flat.items() if k not in ("n_tokens", "token_channels")}  # a checkpoint before kind local
    assert NetworkConfig.from_dict(old).options.n_tokens == NetworkConfig(kind="local").options.n_tokens
    assert NetworkConfig.from_dict({**d, "kind": "elmp", "options": None}).options == PointNetOptions()


def test_jacobian_transpose_equals_autograd(model):
    """``Σ_k J_k(q)ᵀ F_k`` of the Jacobian head against autograd's gradient of ``Σ_k F_k · p_k(q)``
    (``F`` held fixed), for the robot's sphere keypoints and tool points on the TCP, float64."""
    torch.manual_seed(0)
    builder = ObservationBuilder(model, TINY.observation, goal_q=True)
    net = build_network(LOCAL.with_options(jacobian_head=True), builder).double()
    problems, st = _problems_statics(builder)
    g = torch.Generator().manual_seed(2)
    q0 = torch.as_tensor(np.stack([p.start for p in problems]), dtype=torch.float64)
    q = (q0 + 0.3 * torch.randn(q0.shape, generator=g, dtype=torch.float64)).requires_grad_(True)
    kp, _ = net.keypoints(model.frames(q), {"tool_tcp": st["tool_tcp"]})
    F = torch.randn(kp.shape, generator=g, dtype=torch.float64)
    (auto,) = torch.autograd.grad((kp * F).sum(), q)
    jm = joint_map(model.robot, net.kp_frame, net.tcp_index, net.n_tool_kp)
    with torch.no_grad():
        got = jacobian_transpose(model.frames(q), kp, F, jm)
    torch.testing.assert_close(got, auto, rtol=1e-9, atol=1e-10)
    assert jm["moves"][-1].sum() == model.robot.dof  # a tool point moves with every joint
    assert jm["moves"].sum(0).min() >= 1  # every joint moves some keypoint


def _variant_inputs(model, variant: str):
    """A float64 network of ``variant`` (seeded), its Policy, the test problems' statics, their
    starts and FK there."""
    torch.manual_seed(0)
    builder = ObservationBuilder(model, TINY.observation, goal_q=True)
    net = build_network(LOCAL.with_options(**VARIANTS[variant]), builder).double()
    problems, st = _problems_statics(builder)
    q = torch.as_tensor(np.stack([p.start for p in problems]), dtype=torch.float64)
    return net, Policy(net, builder), st, q, model.frames(q)


def _normal_pushes(model, net, frames, ctx, st) -> torch.Tensor:
    """``Σ_k J_kᵀ (0.5 · n_k)`` at ``frames``, ``n_k`` the unit vector from keypoint k's nearest point
    of the scene cloud to it (tool keypoints only with a tool): the push of a length of 1 everywhere
    at push_scale 0.5, computed apart from the network."""
    kp, _ = net.keypoints(frames, ctx)
    scene = st["scene"].to(kp.dtype)
    # the network's nearest point (among its nearest tokens' cells: test_nearest_points_match_a_whole_
    # cloud_search), which is the whole cloud's for nearly every keypoint
    nearest = nearest_points(kp, scene, ctx["cells"], nearest_tokens(kp, ctx["token_xyz"], net.opts.neighbours))
    assert (nearest == torch.cdist(kp, scene).argmin(-1)).double().mean() > 0.95
    near = scene.gather(1, nearest[..., None].expand(-1, -1, 3))
    n = (kp - near) / (kp - near).norm(dim=-1, keepdim=True)
    keep = torch.ones(kp.shape[:2], dtype=kp.dtype)
    keep[:, -net.n_tool_kp :] = st["has_tool"].to(kp.dtype)[:, None]
    jm = joint_map(model.robot, net.kp_frame, net.tcp_index, net.n_tool_kp)
    return jacobian_transpose(frames, kp, 0.5 * n * keep[..., None], jm)


def test_the_normal_push_is_along_each_keypoints_outward_normal(model):
    """push_normal: with only the normal output acting (a length of 1 everywhere), the head adds
    ``Σ_k J_kᵀ (push_scale · n_k)``, ``n_k`` the unit vector from the keypoint's nearest point of
    the scene cloud to the keypoint; tool keypoints only with a tool."""
    net, policy, st, q, frames = _variant_inputs(model, "push_normal")
    with torch.no_grad():
        ctx = policy.context(st)
        base = policy.step(q, frames, ctx)
        net.push[-1].bias[3] = 1.0  # (its weights start at zero: the length is 1 for every keypoint)
        got = policy.step(q, frames, ctx) - base
        want = _normal_pushes(model, net, frames, ctx, st)
    assert not bool(st["has_tool"].all())  # (a row without a tool: its tool keypoints push nothing)
    torch.testing.assert_close(got, want, rtol=1e-9, atol=1e-10)
    with pytest.raises(InputError, match="push_normal=true needs") as e:  # (the config refuses it, naming --network)
        LOCAL.with_options(jacobian_head=True, push_hidden=8, push_normal=True)
    assert e.value.field == "network"


def test_the_lookahead_pushes_along_the_normals_at_the_proposed_configuration(model):
    """lookahead: with only its length acting (1 everywhere), the step adds ``Σ_k J_k(q')ᵀ
    (push_scale · n'_k)`` at ``q' = q + Δq`` (the step without it), ``n'_k`` the outward normal from
    keypoint k's nearest scene point at q'; the config refuses it without its needs, naming --network;
    such a network has a numpy step (tested equal in tests/policy/test_fast.py)."""
    from elmp.policy.fast import supports

    net, policy, st, q, frames = _variant_inputs(model, "lookahead")
    with torch.no_grad():
        ctx = policy.context(st)
        base = policy.step(q, frames, ctx)  # (the look-ahead's last layer is zero: this is the step without it)
        net.look[-1].bias[0] = 1.0
        got = policy.step(q, frames, ctx) - base
        want = _normal_pushes(model, net, model.frames(q + base).double(), ctx, st)
    torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-7)
    assert got.abs().max() > 1e-3  # (it acts)
    assert supports(net.float())
    with pytest.raises(InputError, match="lookahead=true needs") as e:
        LOCAL.with_options(jacobian_head=True, lookahead=True)
    assert e.value.field == "network"
    with pytest.raises(InputError, match="lookahead_target=true needs"):
        LOCAL.with_options(lookahead_target=True)
    # the target's distance is read where the step lands: a network with it differs from one without
    wide, wpolicy, *_ = _variant_inputs(model, "lookahead_target")
    with torch.no_grad():
        wide.look[-1].weight.normal_(std=0.5)
        c = wpolicy.context(st)
        one = wpolicy.step(q, frames, c)
        wide.look[0].weight[:, -1] += 1.0  # (the column of the distance to the target)
        assert (wpolicy.step(q, frames, c) - one).abs().max() > 1e-6


def test_lookahead_steps_apply_the_lookahead_again_where_it_landed(model):
    """lookahead_steps=2: the step is the one-look step plus a second look-ahead at the
    configuration the first landed on (the same weights: the one-step network's state loads as it
    is); the option refuses 0, more than 8, and a network without the look-ahead, naming --network."""
    net, policy, st, q, frames = _variant_inputs(model, "lookahead_target")
    with torch.no_grad():
        net.look[-1].weight.normal_(std=0.5)
        net.look[-1].bias.fill_(0.3)
        two = build_network(net.cfg.with_options(lookahead_steps=2), policy.builder).double()
        two.load_state_dict(net.state_dict())
        ctx = policy.context(st)
        first = policy.step(q, frames, ctx)
        mask = torch.ones(q.shape[0], net.n_kp, 1, dtype=q.dtype)
        mask[:, -net.n_tool_kp :] = st["has_tool"].to(q.dtype)[:, None, None]
        want = first + net._look(q + first, ctx, None, lambda v: v, mask)
        got = Policy(two, policy.builder).step(q, frames, ctx)
    torch.testing.assert_close(got, want, rtol=1e-9, atol=1e-10)
    assert (got - first).abs().max() > 1e-4  # (the second look acts)
    for bad in ({"lookahead_steps": 0}, {"lookahead_steps": 9}, {"lookahead": False, "lookahead_target": False,
                                                                 "lookahead_steps": 2}):  # fmt: skip
        with pytest.raises(InputError, match="lookahead_steps") as e:
            net.cfg.with_options(**bad)
        assert e.value.field == "network"
