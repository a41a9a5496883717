"""Observations: layout, what each segment holds, FPS-ordered prefixes, gradients through FK."""

import numpy as np
import pytest
import torch

from elmp.policy.observation import (
    BUCKET_FPS_MIN,
    ROBOT,
    SCENE,
    TARGET,
    ObservationBuilder,
    fps_indices,
    fps_order,
    rank_interleave,
    stack_statics,
)
from elmp.policy.presets import get_preset


@pytest.fixture(scope="module")
def setup(model):
    from elmp.problems.sampling import sample_problems

    obs = get_preset("cpu").observation
    probs = sample_problems("cubby", 2, seed=9301) + sample_problems("tabletop", 1, seed=9302, tool="none")
    return obs, probs, ObservationBuilder(model, obs), ObservationBuilder(model, obs, tool_points=False)


def build(builder, probs, q=None, seed=0):
    model = builder.model
    st = stack_statics([builder.statics(p, np.random.default_rng([seed, i])) for i, p in enumerate(probs)])
    if q is None:
        q = torch.as_tensor(np.stack([p.start for p in probs]), dtype=model.dtype)
    return builder.build(q, model.frames(q), st), st, q


def test_layout_and_segment_contents(setup, model):
    obs, probs, builder, _ = setup
    o, st, q = build(builder, probs)
    pts = o["points"]
    assert pts.shape == (3, obs.total, 4)
    cls = pts[0, :, 3]
    assert (cls[: obs.n_robot] == ROBOT).all() and (cls[obs.n_robot : -obs.n_target] == SCENE).all()
    assert (cls[-obs.n_target :] == TARGET).all()
    assert o["q_norm"].abs().max() <= 1 and o["pose"].shape == (3, 12) and o["tool_box"].shape == (3, 7)
    frames = model.frames(q)
    for b, p in enumerate(probs):
        xyz = pts[b, :, :3].numpy()
        assert np.abs(p.scene.sdf(xyz[obs.n_robot : -obs.n_target])).max() < 2e-3  # on the obstacles
        robot = xyz[: obs.n_robot]
        if p.tool is None:
            ref = model.surface.points(frames[b : b + 1], obs.n_robot)[0].numpy()
            np.testing.assert_allclose(np.sort(robot, 0), np.sort(ref, 0), atol=1e-9)  # all on the links
            assert o["tool_box"][b].abs().sum() == 0
        else:
            T = frames[b, model.tcp_index].numpy()
            local = (robot - T[:3, 3]) @ T[:3, :3]
            on_tool = np.abs(p.tool.sdf(local)) < 2e-3  # 2 mm: points near hidden faces the sampler keeps
            assert on_tool.sum() >= obs.n_tool  # the tool's points ride on the TCP
            assert o["tool_box"][b, 0] == 1
        Tt = p.target.matrix
        tgt = (xyz[-obs.n_target :] - Tt[:3, 3]) @ Tt[:3, :3]  # in the target TCP frame
        np.testing.assert_allclose(o["pose"][b, :3].numpy(), Tt[:3, 3], atol=1e-6)
        assert np.linalg.norm(tgt.mean(0)) < 0.3


def test_bbox_observation_has_no_tool_points(setup, model):
    obs, probs, _, builder = setup
    o, _, q = build(builder, probs[:1])
    assert probs[0].tool is not None
    ref = model.surface.points(model.frames(q), obs.n_robot)[0].numpy()
    np.testing.assert_allclose(np.sort(o["points"][0, : obs.n_robot, :3].numpy(), 0), np.sort(ref, 0), atol=1e-9)
    assert o["tool_box"][0, 0] == 1  # the tool is given as its box instead


def test_robot_points_are_differentiable_in_q(setup):
    _, probs, builder, _ = setup
    q = torch.as_tensor(np.asarray(probs[0].start)[None], dtype=torch.float64).requires_grad_(True)

    def f(q):
        return build(builder, probs[:1], q)[0]["points"][:, ::100, :3]

    assert torch.autograd.gradcheck(f, (q,), eps=1e-6, atol=1e-6)


def test_segments_are_in_spread_order(setup):
    obs, probs, builder, _ = setup
    o, _, _ = build(builder, probs[:1])
    xyz = o["points"][0, :, :3]

    def min_gap(p):  # mean nearest-neighbour distance
        d = torch.cdist(p, p) + torch.eye(len(p)) * 1e9
        return d.min(1).values.mean()

    scene = xyz[obs.n_robot : obs.n_robot + obs.n_scene]
    robot = xyz[: obs.n_robot]
    g = torch.Generator().manual_seed(0)
    for seg in (scene, robot):
        rand = seg[torch.randperm(len(seg), generator=g)[:64]]
        assert min_gap(seg[:64]) > 1.3 * min_gap(rand)  # a prefix is spread, a random subset is not


def test_fps_order_and_rank_interleave():
    x = np.random.default_rng(0).random((500, 3))
    y = fps_order(x, 300, np.random.default_rng(1), n_fps=20)
    assert len(y) == 300 and len({tuple(r) for r in y}) == 300
    assert (y[0] == x[0]).all()
    order = rank_interleave([30, 10])
    assert sorted(order.tolist()) == list(range(40))
    first = order[:8]
    assert (first < 30).sum() == 6 and (first >= 30).sum() == 2  # prefixes keep the 3:1 ratio


def greedy_fps(x: np.ndarray, m: int, start: int) -> np.ndarray:
    """Textbook farthest-point sampling (the oracle): each next point maximises the distance to
    those already chosen."""
    chosen = [start]
    d = np.linalg.norm(x - x[start], axis=1)
    for _ in range(m - 1):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(x - x[chosen[-1]], axis=1))
    return np.array(chosen)


@pytest.mark.parametrize("n", [BUCKET_FPS_MIN - 1, BUCKET_FPS_MIN, 4096, 8192])
def test_fps_indices_is_an_exact_farthest_point_sample(n):
    """Below BUCKET_FPS_MIN the plain FPS from index 0, from it on QuickFPS from a start point of
    its own; both the greedy sequence of the textbook algorithm from their first point."""
    x = np.random.default_rng(n).random((n, 3)).astype(np.float32)
    idx = fps_indices(x, 256)
    assert len(np.unique(idx)) == 256
    if n < BUCKET_FPS_MIN:
        assert idx[0] == 0
    np.testing.assert_array_equal(idx, greedy_fps(x.astype(np.float64), 256, int(idx[0])))
    np.testing.assert_array_equal(idx, fps_indices(x, 256))  # deterministic


def test_fps_indices_with_duplicate_points():
    """A cloud of few distinct points repeated (a depth camera's, say) still gives m indices."""
    x = np.repeat(np.random.default_rng(0).random((40, 3)), 60, axis=0).astype(np.float32)  # 2400 points
    idx = fps_indices(x, 100)
    assert len(idx) == 100 and len(np.unique(x[idx], axis=0)) == 40
    y = fps_order(x, 500, np.random.default_rng(1), n_fps=100)
    assert y.shape == (500, 3)


def test_statics_are_deterministic_under_their_seed(setup):
    _, probs, builder, _ = setup
    a = builder.statics(probs[0], np.random.default_rng(5))
    b = builder.statics(probs[0], np.random.default_rng(5))
    c = builder.statics(probs[0], np.random.default_rng(6))
    np.testing.assert_array_equal(a.scene, b.scene)
    assert not np.array_equal(a.scene, c.scene)


def test_goal_configuration_from_the_problem_or_ik(setup, model):
    import dataclasses

    from elmp.errors import InputError
    from elmp.policy.observation import goal_configuration
    from elmp.policy.rollout import pose_errors
    from elmp.types import Pose

    _, probs, _, _ = setup
    p = probs[0]
    assert np.allclose(goal_configuration(p), p.goal_configuration)
    free = dataclasses.replace(p, goal_configuration=None)
    g = goal_configuration(free)  # analytic IK: reaches the target pose, inside the limits
    T = model.tcp(model.frames(torch.as_tensor(g[None], dtype=model.dtype)))
    dp, dr = pose_errors(T, torch.as_tensor(p.target.matrix[None], dtype=model.dtype))
    assert float(dp[0]) < 1e-3 and float(dr[0]) < 0.5
    assert np.all(g >= model.robot.lower - 1e-9) and np.all(g <= model.robot.upper + 1e-9)
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]  # 3 m away: out of reach
    with pytest.raises(InputError, match="target"):
        goal_configuration(dataclasses.replace(free, target=Pose.from_matrix(far)))


def test_goal_q_observation_and_network(setup, model):
    from elmp.policy.networks import PolicyNet

    obs, probs, _, _ = setup
    builder = ObservationBuilder(model, obs, goal_q=True)
    o, st, q = build(builder, probs)
    assert torch.allclose(
        st["goal_q"], torch.as_tensor(np.stack([p.goal_configuration for p in probs]), dtype=st["goal_q"].dtype)
    )
    assert torch.allclose(o["goal_norm"], builder.normalise(st["goal_q"].to(model.dtype)))
    import dataclasses

    cfg = dataclasses.replace(get_preset("cpu").network("elmp"), goal_q=True)
    net = PolicyNet(cfg, builder.segments).to(model.dtype)
    assert net.q_encoder[0].in_features == 21
    out = net(o)
    assert out.shape == (len(probs), 7)
    o2 = dict(o, goal_norm=o["goal_norm"] + 0.5)
    assert not torch.allclose(net(o2), out)  # the goal configuration reaches the output
