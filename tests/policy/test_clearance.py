"""The clearance projection: distances against a brute-force oracle, their gradient in q (finite
differences, float64), that a projection moves spheres out of the cloud and leaves clear or
scene-less rows alone, bad configurations, and that rollout without it is unchanged."""

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.policy.clearance import ClearanceConfig, CloudClearance
from elmp.problems.sampling import sample_problems


def _oracle(model, q, cloud, tool):
    """min over cloud points of ‖c − p‖ − r for each sphere, numpy, base spheres left out."""
    frames = model.frames(torch.as_tensor(q[None], dtype=torch.float64))
    ts = None if tool is None else torch.as_tensor(np.asarray(tool.spheres)[None], dtype=torch.float64)
    c, r = model.all_spheres(frames, ts)
    c, r = c[0].numpy(), r[0].numpy()
    d = np.linalg.norm(c[:, None] - cloud[None], axis=-1).min(1) - r
    M = model.num_robot_spheres
    keep = np.ones(len(d), bool)
    keep[:M] = ~model.static_spheres.numpy()
    return d, keep


@pytest.fixture(scope="module")
def cloud_case(model):
    rng = np.random.default_rng(0)
    tool = next(p.tool for p in sample_problems("cubby", 8, seed=3) if p.tool is not None)
    q = np.asarray(model.robot.neutral, float)
    frames = model.frames(torch.as_tensor(q[None], dtype=torch.float64))
    tcp = model.tcp(frames)[0].numpy()
    # a cloud around the TCP (the tool sits in it) and a wall further off
    near = tcp[:3, 3] + rng.normal(scale=0.06, size=(300, 3))
    wall = np.c_[np.full(200, 0.9), rng.uniform(-0.5, 0.5, 200), rng.uniform(0, 1, 200)]
    return q, np.vstack([near, wall]), tool


def test_distances_match_a_brute_force_oracle(model, cloud_case):
    q, cloud, tool = cloud_case
    cc = CloudClearance(model, torch.as_tensor(cloud[None]), torch.as_tensor(np.asarray(tool.spheres)[None]),
                        config=ClearanceConfig(taper=0.0))  # fmt: skip
    d = cc.distances(model.frames(torch.as_tensor(q[None], dtype=torch.float64)))[0][0].numpy()
    ref, keep = _oracle(model, q, cloud, tool)
    np.testing.assert_allclose(d[keep], ref[keep], atol=1e-12)
    assert (d[~keep] > 1e3).all()  # the fixed base is left out


def test_a_bound_changes_only_the_far_spheres(model, cloud_case):
    q, cloud, tool = cloud_case
    cc = CloudClearance(model, torch.as_tensor(cloud[None]), torch.as_tensor(np.asarray(tool.spheres)[None]),
                        config=ClearanceConfig(taper=0.0))  # fmt: skip
    frames = model.frames(torch.as_tensor(q[None], dtype=torch.float64))
    full, _ = cc.distances(frames)
    _, r = model.all_spheres(frames, cc.tool_spheres)
    bound = 0.1
    near, idx = cc.distances(frames, bound=bound)
    within = (full + r) < bound  # the nearest point lies within the bound of the centre
    assert within.any() and (~within & (full < 1e3)).any()
    torch.testing.assert_close(near[within], full[within])
    assert (near[~within] > 1e3).all() and (idx[~within] == -1).all()
    again, _ = cc.distances(frames, nearest=idx)  # reusing the indices gives the same distances
    torch.testing.assert_close(again, near)


def test_gradient_in_q_matches_finite_differences(model, cloud_case):
    q, cloud, tool = cloud_case
    cc = CloudClearance(model, torch.as_tensor(cloud[None]), torch.as_tensor(np.asarray(tool.spheres)[None]),
                        config=ClearanceConfig(taper=0.0))  # fmt: skip
    M = model.num_robot_spheres

    def f(x):
        return cc.distances(model.frames(x))[0][0, M:].clamp_max(1.0).sum()  # the tool's spheres

    x = torch.as_tensor(q[None], dtype=torch.float64).requires_grad_(True)
    (g,) = torch.autograd.grad(f(x), x)
    eps = 1e-6
    fd = np.array([(f(x.detach() + eps * e) - f(x.detach() - eps * e)).item() / (2 * eps)
                   for e in torch.eye(7, dtype=torch.float64)[:, None]])  # fmt: skip
    np.testing.assert_allclose(g[0].numpy(), fd, rtol=1e-5, atol=1e-7)


def test_projection_moves_spheres_out_and_keeps_the_rest(model, cloud_case):
    q, cloud, tool = cloud_case
    B = 3
    scene = torch.as_tensor(np.stack([cloud, cloud, cloud + 5.0]))  # row 2: the cloud is far away
    ts = torch.as_tensor(np.stack([np.asarray(tool.spheres)] * B))
    has = torch.tensor([True, False, True])
    cfg = ClearanceConfig(margin=0.03, iterations=20, step=1.0, taper=0.0, max_correction=0.0)  # unbounded
    cc = CloudClearance(model, scene, ts, has, cfg)
    q0 = torch.as_tensor(np.stack([q] * B), dtype=torch.float64)
    q1 = cc.project(q0)

    def energy(qq):
        return torch.relu(cfg.margin - cc.distances(model.frames(qq))[0]).square().sum(-1)

    e0, e1 = energy(q0), energy(q1)
    assert e0[0] > 0 and e1[0] < 0.5 * e0[0]  # row 0: the tool starts inside the cloud
    assert torch.equal(q1[1], q0[1])  # no scene: never moved
    assert e0[2] == 0 and torch.equal(q1[2], q0[2])  # clear by the margin: unchanged
    lo, hi = model.lower, model.upper
    assert bool(((q1 >= lo) & (q1 <= hi)).all())


def test_an_empty_cloud_moves_nothing(model):
    q = torch.zeros(2, 7, dtype=torch.float64)
    cc = CloudClearance(model, torch.zeros(2, 0, 3, dtype=torch.float64), config=ClearanceConfig(taper=0.0))
    assert torch.equal(cc.project(q), q)


@pytest.mark.parametrize(
    "kw, field",
    [({"margin": float("nan")}, "clearance.margin"), ({"margin": -0.1}, "clearance.margin"),
     ({"step": float("inf")}, "clearance.step"), ({"iterations": 1.5}, "clearance.iterations"),
     ({"iterations": -1}, "clearance.iterations"), ({"iterations": True}, "clearance.iterations")],
)  # fmt: skip
def test_bad_configurations_name_the_field(kw, field):
    with pytest.raises(InputError) as e:
        ClearanceConfig(**kw)
    assert e.value.field == field


def test_bad_cloud_shape_names_the_field(model):
    with pytest.raises(InputError) as e:
        CloudClearance(model, torch.zeros(5, 3))
    assert e.value.field == "scene"
    with pytest.raises(InputError) as e:  # a tapered margin (the default) needs the targets
        CloudClearance(model, torch.zeros(1, 5, 3))
    assert e.value.field == "target"


def test_the_margin_tapers_to_zero_at_the_target(model, cloud_case):
    q, cloud, tool = cloud_case
    frames = model.frames(torch.as_tensor(q[None], dtype=torch.float64))
    tcp = model.tcp(frames)[0, :3, 3]
    cfg = ClearanceConfig(margin=0.04, taper=0.2)
    for dist, want in ((0.0, 0.0), (0.05, 0.01), (0.1, 0.02), (0.3, 0.04)):
        target = (tcp + torch.tensor([dist, 0.0, 0.0], dtype=torch.float64))[None]
        cc = CloudClearance(model, torch.as_tensor(cloud[None]), config=cfg, target=target)
        assert cc.margins(frames).item() == pytest.approx(want)


def test_rollout_with_zero_iterations_is_the_network_alone(model):
    from dataclasses import replace

    from elmp.policy.checkpoint import fresh_checkpoint, load_policy
    from elmp.policy.presets import get_preset
    from elmp.policy.rollout import rollout

    tiny = get_preset("tiny")
    ck = fresh_checkpoint(replace(tiny.network("local"), goal_q=True), tiny.observation, seed=1)
    policy = load_policy(ck)
    net, builder = policy.net, policy.builder
    problems = sample_problems("cubby", 2, seed=5)
    a = rollout(net, builder, problems, max_steps=6, seed=3)
    b = rollout(net, builder, problems, max_steps=6, seed=3, clearance=ClearanceConfig(iterations=0))
    c = rollout(net, builder, problems, max_steps=6, seed=3, clearance=ClearanceConfig(margin=0.2, iterations=3))
    for x, y in zip(a.configurations, b.configurations):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(a.configurations, c.configurations))


def test_clearance_clouds_are_per_problem_and_seeded(model):
    from dataclasses import replace

    from elmp.geometry.cloud import PointCloud
    from elmp.policy.clearance import clearance_clouds
    from elmp.types import Scene

    ps = sample_problems("cubby", 2, seed=4)
    pts = np.random.default_rng(0).uniform(-1, 1, (500, 3))
    cloud_scene = replace(ps[0], scene=Scene((), cloud=PointCloud(pts, radius=0.01)))
    empty = replace(ps[0], scene=Scene(()))
    c = clearance_clouds([ps[0], ps[1], cloud_scene, empty], 1000, [5, 6, 7, 8])
    assert c["scene"].shape == (4, 1000, 3)
    assert c["has_scene"].tolist() == [True, True, True, False]
    assert c["point_radius"].tolist() == [0.0, 0.0, 0.01, 0.0]
    # on the obstacles' surfaces (exact SDF ~ 0), a point-cloud scene's own points
    assert np.abs(ps[0].scene.sdf(c["scene"][0].numpy())).max() < 2e-3  # (the sampler works in float32)
    assert {tuple(x) for x in c["scene"][2].numpy().round(12)} <= {tuple(x) for x in pts.round(12)}
    # a problem's cloud depends on its own seed, not on its place in the batch
    alone = clearance_clouds([ps[1]], 1000, [6])
    assert torch.equal(alone["scene"][0], c["scene"][1])
    assert not torch.equal(clearance_clouds([ps[1]], 1000, [9])["scene"][0], c["scene"][1])


def test_point_radius_is_subtracted(model, cloud_case):
    q, cloud, tool = cloud_case
    frames = model.frames(torch.as_tensor(q[None], dtype=torch.float64))
    cfg = ClearanceConfig(taper=0.0)
    a = CloudClearance(model, torch.as_tensor(cloud[None]), config=cfg).distances(frames)[0]
    b = CloudClearance(model, torch.as_tensor(cloud[None]), config=cfg, point_radius=torch.tensor([0.02])).distances(
        frames
    )[0]
    keep = a < 1e3
    torch.testing.assert_close(b[keep], a[keep] - 0.02)


def test_rows_never_see_each_others_clouds(model, cloud_case):
    """Row 1's cloud lies 3 km away: its spheres' nearest points are still its own (the rows'
    shift in the shared KD-tree follows the clouds' extent)."""
    q, cloud, _ = cloud_case
    far = cloud + np.array([3000.0, 0.0, 0.0])
    cc = CloudClearance(model, torch.as_tensor(np.stack([cloud, far])), config=ClearanceConfig(taper=0.0))
    frames = model.frames(torch.as_tensor(np.stack([q, q]), dtype=torch.float64))
    d, _ = cc.distances(frames)
    ref0, keep = _oracle(model, q, cloud, None)
    ref1, _ = _oracle(model, q, far, None)
    np.testing.assert_allclose(d[0].numpy()[keep], ref0[keep], atol=1e-9)
    np.testing.assert_allclose(d[1].numpy()[keep], ref1[keep], rtol=1e-12)


def test_a_non_finite_row_is_left_alone_and_corrections_are_bounded(model, cloud_case):
    q, cloud, tool = cloud_case
    ts = torch.as_tensor(np.stack([np.asarray(tool.spheres)] * 2))
    cfg = ClearanceConfig(margin=0.3, iterations=1, step=50.0, taper=0.0, max_correction=0.02)  # a huge step
    cc = CloudClearance(model, torch.as_tensor(np.stack([cloud, cloud])), ts, config=cfg)
    q0 = torch.as_tensor(np.stack([q, q]), dtype=torch.float64)
    q0[1, 3] = float("nan")  # a bad network output in row 1
    q1 = cc.project(q0)
    assert torch.isnan(q1[1, 3]) and torch.equal(q1[1, :3], q0[1, :3])  # not moved, no crash
    moved = (q1[0] - q0[0]).abs()
    assert moved.max() > 0 and moved.max() <= 0.02 + 1e-12  # bounded per joint


def test_an_expanded_batch_shares_one_tree_and_gives_the_same_distances(model, cloud_case):
    q, cloud, tool = cloud_case
    one = torch.as_tensor(cloud[None])
    K = 4
    cfg = ClearanceConfig(taper=0.0)
    shared = CloudClearance(model, one.expand(K, -1, -1), config=cfg)
    copied = CloudClearance(model, one.repeat(K, 1, 1), config=cfg)
    assert shared._kdtree().n == len(cloud) and copied._kdtree().n == K * len(cloud)
    assert len(shared._grids()[5]) == len(cloud) and len(copied._grids()[5]) == K * len(cloud)
    rng = np.random.default_rng(2)
    qs = torch.as_tensor(q + rng.normal(scale=0.2, size=(K, 7)), dtype=torch.float64)
    frames = model.frames(qs)
    torch.testing.assert_close(shared.distances(frames)[0], copied.distances(frames)[0], rtol=0, atol=0)
    rows = torch.tensor([2, 0])
    torch.testing.assert_close(shared.project(qs[rows], rows), copied.project(qs[rows], rows), rtol=0, atol=0)


@pytest.mark.parametrize("taper", [0.0, 0.25])
def test_the_numpy_projection_equals_the_tensor_projection(model, cloud_case, taper):
    """project on the CPU (numpy, compiled FK and Jacobian) against the tensor projection
    (autograd), on configurations around the cloud: some clear (returned as they are), some
    moved, rows subsets, a row without scene."""
    q0, cloud, tool = cloud_case
    rng = np.random.default_rng(5)
    B = 4
    scene = torch.as_tensor(np.stack([cloud] * B))
    ts = torch.as_tensor(np.stack([np.asarray(tool.spheres)] * B))
    has = torch.tensor([True, True, False, True])
    frames0 = model.frames(torch.as_tensor(q0[None], dtype=torch.float64))
    target = model.tcp(frames0)[:, :3, 3].repeat(B, 1) + torch.as_tensor(rng.normal(scale=0.2, size=(B, 3)))
    cc = CloudClearance(model, scene, ts, has, ClearanceConfig(taper=taper), target)
    lo, hi = model.robot.lower, model.robot.upper
    seen = set()
    for k in range(60):
        scale = [0.02, 0.3, 1.5][k % 3]
        q = torch.as_tensor(np.clip(q0 + rng.normal(scale=scale, size=(B, len(q0))), lo, hi))
        rows = None if k % 2 else torch.tensor([0, 2, 3])
        qq = q if rows is None else q.index_select(0, rows)
        want = cc.project(qq, rows, tensors=True)
        got = cc.project(qq, rows)
        torch.testing.assert_close(got, want, rtol=0, atol=1e-10)
        moved = bool((want != qq).any())
        if not moved:
            assert torch.equal(got, qq)  # a clear batch comes back as it is
        seen.add(moved)
    assert seen == {True, False}  # both cases were tested


def test_the_jacobian_kernel_is_the_autograd_gradient(model):
    from elmp.robot.compiled import fk_frames, frame_points, points_jacobian_t

    rng = np.random.default_rng(0)
    q = rng.uniform(model.lower.numpy(), model.upper.numpy(), (3, model.robot.dof))
    frame = np.asarray(model.spheres.frame)
    local = np.broadcast_to(np.asarray(model.spheres.centres, dtype=np.float64), (3, len(frame), 3)).copy()
    F = fk_frames(model.robot, q)
    c = frame_points(F, frame, local)
    f = rng.normal(size=c.shape)
    qt = torch.as_tensor(q).requires_grad_(True)
    (want,) = torch.autograd.grad((model.robot_sphere_centres(model.kin(qt)) * torch.as_tensor(f)).sum(), qt)
    np.testing.assert_allclose(points_jacobian_t(model.robot, F, frame, c, f), want.numpy(), atol=1e-12, rtol=0)


def test_the_projection_skips_only_spheres_that_cannot_reach_the_margin(model, cloud_case, monkeypatch):
    """Along a path of small steps through the cloud, the projection that keeps its last check
    (and looks up only the spheres whose clearance less their motion may be under the margin)
    returns exactly what a fresh projection, which looks up every sphere, returns — and asks the
    cloud about far fewer spheres."""
    from elmp.policy import clearance

    asked = [0]
    look_up = clearance._look_up

    def counting(c, ask, *args):
        asked[0] += int(ask.sum())
        return look_up(c, ask, *args)

    monkeypatch.setattr(clearance, "_look_up", counting)
    q0, cloud, tool = cloud_case
    tcp = model.tcp(model.frames(torch.as_tensor(q0[None], dtype=torch.float64)))[0].numpy()
    # a box of points beside the TCP, which the path sweeps the tool through, and the far wall
    box = tcp[:3, 3] + np.array([0.12, 0.0, 0.0]) + np.random.default_rng(1).uniform(-0.04, 0.04, (400, 3))
    scene = torch.as_tensor(np.vstack([box, cloud[300:]])[None])
    ts = torch.as_tensor(np.asarray(tool.spheres)[None])
    cfg = ClearanceConfig(margin=0.05, taper=0.0)
    kept = CloudClearance(model, scene, ts, None, cfg)
    kept_asked = 0
    rng = np.random.default_rng(2)
    direction = rng.normal(size=len(q0))
    direction /= np.abs(direction).max()
    lo, hi = model.robot.lower, model.robot.upper
    fresh_asked = moved = 0
    for t in range(160):  # (steps of at most 5 mrad a joint: a policy's steps near contact)
        q = np.clip(q0 + (t - 80) * 0.005 * direction, lo, hi)[None]
        fresh = CloudClearance(model, scene, ts, None, cfg)
        before = asked[0]
        want = fresh.project_array(q)
        fresh_asked += asked[0] - before
        before = asked[0]
        got = kept.project_array(q)
        kept_asked += asked[0] - before
        np.testing.assert_array_equal(got, want)
        moved += not np.array_equal(want, q)
    assert moved > 5  # (the path passes through the cloud: the projection acts)
    assert kept_asked < 0.5 * fresh_asked  # (here 0.28)
