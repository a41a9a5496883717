import numpy as np
import torch

from elmp.robot.ik import dls_ik, panda_ik
from elmp.robot.kinematics import Kinematics
from elmp.robot.spheres import load_link_mesh
from elmp.robot.surface import allocate


def test_allocate_is_proportional_and_exact():
    c = allocate(100, np.array([1.0, 2.0, 7.0]))
    assert c.sum() == 100 and list(c) == [10, 20, 70]
    assert allocate(7, np.array([1.0, 1.0, 1.0])).sum() == 7


def test_robot_points_lie_on_link_meshes_and_follow_fk(robot, model, random_q):
    surf = model.surface
    q = torch.as_tensor(random_q[:4])
    f = model.frames(q)
    pts = surf.points(f, 2048)
    assert pts.shape == (4, 2048, 3)
    # moving back into each link frame, every point is on that link's mesh surface
    local, fidx = surf._selection(2048, surf.links)
    for name in surf.links:
        m = (fidx == robot.frame_index(name)).numpy()
        mesh = load_link_mesh(robot, name)
        T = f[1, robot.frame_index(name)].numpy()
        back = (pts[1].numpy()[m] - T[:3, 3]) @ T[:3, :3]
        _, dist, _ = mesh.nearest.on_surface(back)
        assert dist.max() < 1e-9
    # prefixes are spread out: the first 64 points of a link are farther apart than random ones
    first = surf.local["panda_link5"][:64]
    d = np.linalg.norm(first[:, None] - first[None], axis=-1) + np.eye(64)
    assert d.min() > 0.01


def test_robot_points_are_differentiable(model, random_q):
    q = torch.as_tensor(random_q[:2]).requires_grad_(True)
    pts = model.surface.points(model.frames(q), 256)
    pts.sum().backward()
    assert torch.isfinite(q.grad).all() and q.grad.abs().sum() > 0


def test_gripper_points_in_tcp_frame(model):
    g = model.surface.gripper_points_tcp(128)
    assert g.shape == (128, 3)
    assert g[:, 2].max() < 0.01 and g[:, 2].min() > -0.135  # from the back of the hand to the fingertips
    assert np.abs(g[:, 1]).max() < 0.11


def test_panda_ik_reaches_poses(robot, random_q):
    kin = Kinematics(robot, torch.float64)
    T = kin(torch.as_tensor(random_q[:40]))[:, robot.frame_index("tcp")].numpy()
    solved = 0
    for k in range(40):
        s = panda_ik(robot, T[k], np.linspace(-2.8, 2.8, 8))
        if len(s):
            solved += 1
            assert robot.within_limits(s).all()
            Ts = kin(torch.as_tensor(s))[:, robot.frame_index("tcp")].numpy()
            np.testing.assert_allclose(Ts, np.broadcast_to(T[k], Ts.shape), atol=1e-9)
    assert solved >= 30


def test_dls_ik_converges_from_nearby_seeds(robot, random_q):
    kin = Kinematics(robot, torch.float64)
    q = torch.as_tensor(random_q[:30])
    T = kin(q)[:, robot.frame_index("tcp")]
    rng = np.random.default_rng(0)
    seed = kin.clamp(q + torch.as_tensor(rng.normal(0, 0.1, q.shape)))
    qs, res = dls_ik(kin, T, seed, iters=60)
    assert (res < 1e-4).float().mean() >= 0.8
    assert ((qs >= kin.lower - 1e-9) & (qs <= kin.upper + 1e-9)).all()


def test_collision_free_goals_reach_the_pose_nearest_first(model, random_q):
    from elmp.robot.ik import collision_free_goals, tcp_pose_errors

    goal, start = random_q[0], random_q[1]
    T = model.tcp(model.frames(torch.as_tensor(goal[None])))[0].numpy()
    calls = []

    def valid_many(q):  # "collides" when q1 > 0: the goals must honour it
        calls.append(len(q))
        return q[:, 1] <= 0.0

    goals, source = collision_free_goals(model, T, start, valid_many, n_goals=3, separation=0.2)
    assert source == "analytic" and 1 <= len(goals) <= 3 and calls
    pos, rot = tcp_pose_errors(model, goals, T)
    assert pos.max() < 1e-5 and rot.max() < 1e-3
    assert (goals[:, 1] <= 0).all()
    d = np.abs(goals - start).sum(1)
    assert (np.diff(d) >= 0).all()  # nearest to the start first
    sep = np.abs(goals[:, None] - goals[None]).max(-1) + np.eye(len(goals))
    assert sep.min() > 0.2
    # nothing valid anywhere: no goals, said so
    none, src = collision_free_goals(model, T, start, lambda q: np.zeros(len(q), bool))
    assert len(none) == 0 and src == "none"


def test_collision_free_goals_fall_back_to_dls(model, random_q):
    from elmp.robot.ik import collision_free_goals, tcp_pose_errors

    goal = random_q[2]
    T = model.tcp(model.frames(torch.as_tensor(goal[None])))[0].numpy()
    seen = {"n": 0}

    def valid_many(q):  # rejects the analytic solutions (the first call), accepts the DLS ones
        seen["n"] += 1
        return np.full(len(q), seen["n"] > 1)

    goals, source = collision_free_goals(model, T, goal + 0.05, valid_many, n_goals=2)
    assert source == "dls" and len(goals) >= 1
    pos, rot = tcp_pose_errors(model, goals, T)
    assert pos.max() < 0.002 and rot.max() < 3.0


def test_analytic_ik_is_a_per_robot_hook(robot):
    """The Panda names its solver; a robot without one gets no analytic solutions (and the goal
    search falls back to damped least squares), an unknown name is an error naming the field."""
    import dataclasses

    import pytest

    from elmp.errors import InputError
    from elmp.robot.ik import analytic_ik, free_joint_samples, panda_ik

    assert (robot.analytic_ik, robot.ik_free_joint) == ("frankik", 6)
    kin = Kinematics(robot, torch.float64)
    T = kin(torch.as_tensor(robot.neutral[None]))[0, robot.frame_index("tcp")].numpy()
    free = free_joint_samples(robot, 5)
    np.testing.assert_array_equal(free, np.linspace(robot.lower[6], robot.upper[6], 5))
    np.testing.assert_array_equal(analytic_ik(robot, T, free), panda_ik(robot, T, free))
    other = dataclasses.replace(robot, name="arm", analytic_ik=None, ik_free_joint=None)
    assert analytic_ik(other, T, free).shape == (0, 7) and free_joint_samples(other, 5).shape == (0,)
    with pytest.raises(InputError, match="robot.analytic_ik"):
        analytic_ik(dataclasses.replace(robot, analytic_ik="ikfast"), T, free)
