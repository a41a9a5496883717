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
