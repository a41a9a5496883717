import numpy as np
import pybullet as pb
import pytest
import torch

from elmp.robot.description import PANDA_LOWER, PANDA_UPPER, from_urdf
from elmp.robot.kinematics import Kinematics

LINKS = [
    "panda_link1",
    "panda_link3",
    "panda_link5",
    "panda_link7",
    "panda_link8",
    "panda_hand",
    "panda_leftfinger",
    "panda_rightfinger",
]


def _set(cid, body, names, q):
    for j in range(7):
        pb.resetJointState(body, j, q[j], physicsClientId=cid)
    pb.resetJointState(body, names["panda_leftfinger"], 0.04, physicsClientId=cid)
    pb.resetJointState(body, names["panda_rightfinger"], 0.04, physicsClientId=cid)


def test_datasheet_limits_and_named_frames(robot):
    np.testing.assert_array_equal(robot.lower, PANDA_LOWER)
    np.testing.assert_array_equal(robot.upper, PANDA_UPPER)
    assert robot.upper[3] == pytest.approx(-0.0698) and robot.lower[5] == pytest.approx(-0.0175)
    assert robot.flange == "panda_link8" and robot.tcp == "tcp"
    kin = Kinematics(robot, torch.float64)
    F = kin(torch.as_tensor(robot.neutral[None]))[0]
    T_hand_tcp = torch.linalg.inv(F[robot.frame_index("panda_hand")]) @ F[robot.frame_index("tcp")]
    np.testing.assert_allclose(
        T_hand_tcp.numpy(), np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.1034], [0, 0, 0, 1]]), atol=1e-12
    )


def test_fk_matches_pybullet_on_200_configurations(robot, random_q, bullet):
    cid, body, names = bullet
    F = Kinematics(robot, torch.float64)(torch.as_tensor(random_q)).numpy()
    worst = 0.0
    for k, q in enumerate(random_q):
        _set(cid, body, names, q)
        for ln in LINKS:
            st = pb.getLinkState(body, names[ln], computeForwardKinematics=True, physicsClientId=cid)
            T = F[k, robot.frame_index(ln)]
            worst = max(worst, np.abs(np.array(st[4]) - T[:3, 3]).max())
            assert worst <= 1e-5, (k, ln, st[4], T[:3, 3])
            R = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
            assert np.abs(R - T[:3, :3]).max() < 1e-5
    assert worst <= 1e-5


def test_fk_matches_pytorch_kinematics(robot, random_q):
    import pytorch_kinematics as pk

    with open(robot.urdf_path, encoding="utf-8") as f:
        chain = pk.build_chain_from_urdf(f.read()).to(dtype=torch.float64)
    names = chain.get_joint_parameter_names()
    q = torch.as_tensor(random_q)
    full = torch.zeros(len(q), len(names), dtype=torch.float64)
    for i, n in enumerate(names):
        full[:, i] = q[:, robot.joint_names.index(n)] if n in robot.joint_names else 0.04
    ref = chain.forward_kinematics(full)
    F = Kinematics(robot, torch.float64)(q)
    for ln in LINKS + ["panda_grasptarget"]:
        np.testing.assert_allclose(
            F[:, robot.frame_index(ln)].numpy(), ref[ln].get_matrix().numpy(), atol=1e-6
        )  # pk parses origins in float32


def test_tcp_matches_frankik_fk(robot, random_q):
    import frankik

    F = Kinematics(robot, torch.float64)(torch.as_tensor(random_q)).numpy()
    for k in range(50):
        np.testing.assert_allclose(F[k, robot.frame_index("tcp")], frankik.fk(random_q[k]), atol=1e-9)


def test_float32_matches_float64_and_batched_matches_single(robot, random_q):
    q = torch.as_tensor(random_q[:32])
    F64 = Kinematics(robot, torch.float64)(q)
    F32 = Kinematics(robot, torch.float32)(q.float())
    assert F32.dtype == torch.float32
    np.testing.assert_allclose(F32.double().numpy(), F64.numpy(), atol=2e-6)
    for k in range(0, 32, 7):
        np.testing.assert_allclose(
            Kinematics(robot, torch.float64)(q[k : k + 1])[0].numpy(), F64[k].numpy(), atol=1e-14
        )


def test_fk_gradcheck(robot, random_q):
    kin = Kinematics(robot, torch.float64)
    q = torch.as_tensor(random_q[:3]).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: kin(x)[:, [robot.frame_index("tcp"), 5]], (q,))


def test_bad_shape_rejected(robot):
    with pytest.raises(ValueError, match=r"\(B, 7\)"):
        Kinematics(robot)(torch.zeros(3, 6))


def test_another_serial_arm_plugs_in(robot, tmp_path):
    """A two-link planar arm written as URDF compiles and gives its closed-form FK."""
    urdf = tmp_path / "planar.urdf"
    urdf.write_text("""<robot name="planar">
  <link name="base"/><link name="l1"/><link name="l2"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 0 1"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>""")
    tcp = np.eye(4)
    tcp[0, 3] = 0.3
    arm = from_urdf(
        str(urdf),
        name="planar",
        joint_names=["j1", "j2"],
        lower=[-3, -3],
        upper=[3, 3],
        velocity_limits=[1, 1],
        neutral=[0, 0],
        flange="l2",
        tcp_parent="l2",
        tcp_offset=tcp,
    )
    q = torch.tensor([[0.3, -0.7]], dtype=torch.float64)
    p = Kinematics(arm, torch.float64).frame(q, "tcp")[0, :3, 3].numpy()
    a, b = 0.3, 0.3 - 0.7
    np.testing.assert_allclose(p, [0.5 * np.cos(a) + 0.3 * np.cos(b), 0.5 * np.sin(a) + 0.3 * np.sin(b), 0], atol=1e-12)


def test_the_default_robot_is_chosen_in_one_place():
    """Everything built without a robot takes ``default_robot()``; ``use_robot`` switches it for a
    block (a second arm is plugged in once, not in every constructor)."""
    import dataclasses

    import pytest

    from elmp.errors import InputError
    from elmp.robot.description import default_robot, panda, use_robot
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.robot.model import RobotModel, robot_model
    from elmp.robot.sphere_checker import SphereChecker
    from elmp.types import Scene

    assert default_robot() is panda()
    other = dataclasses.replace(panda())  # another description (the same arm: its caches are warm)
    with use_robot(other) as r:
        assert r is other and default_robot() is other
        assert RobotModel().robot is other and robot_model().robot is other
        assert mesh_checker().robot is other and SphereChecker(Scene(()), None).robot is other
        with use_robot("panda"):
            assert default_robot() is panda()
        assert default_robot() is other
    assert default_robot() is panda() and robot_model().robot is panda() and mesh_checker().robot is panda()
    with pytest.raises(InputError, match="unknown robot"):
        with use_robot("ur5"):
            pass


def test_compiled_fk_equals_the_torch_fk(robot):
    """elmp.robot.compiled.fk_frames (numba, for the checkers and sampling) = Kinematics in float64."""
    from elmp.robot.compiled import fk_frames

    qs = np.random.default_rng(5).uniform(robot.lower, robot.upper, (64, robot.dof))
    want = Kinematics(robot, torch.float64)(torch.as_tensor(qs)).numpy()
    np.testing.assert_allclose(fk_frames(robot, qs), want, atol=1e-12)
    np.testing.assert_allclose(fk_frames(robot, qs[0])[0], want[0], atol=1e-12)
    with pytest.raises(ValueError, match="configurations"):
        fk_frames(robot, np.zeros((2, robot.dof + 1)))


def test_compiled_fk_with_tcp_errors_equals_the_frames_and_the_geodesic_angle(robot):
    """fk_tcp_errors (the rollout's stopping test) = fk_frames plus the TCP's position error and
    rotation_angle_between_np, at random targets and at the TCP itself (zero error, to rounding)."""
    from elmp.geometry.transforms import rotation_angle_between_np
    from elmp.robot.compiled import fk_frames, fk_tcp_errors

    rng = np.random.default_rng(8)
    qs = rng.uniform(robot.lower, robot.upper, (32, robot.dof))
    tcp = robot.frame_index(robot.tcp)
    F = fk_frames(robot, qs)
    targets = fk_frames(robot, rng.uniform(robot.lower, robot.upper, (32, robot.dof)))[:, tcp]
    got_F, dp, dr = fk_tcp_errors(robot, qs, tcp, targets)
    np.testing.assert_array_equal(got_F, F)
    np.testing.assert_allclose(dp, np.linalg.norm(F[:, tcp, :3, 3] - targets[:, :3, 3], axis=-1), atol=1e-14)
    want = np.rad2deg(rotation_angle_between_np(F[:, tcp, :3, :3], targets[:, :3, :3]))
    np.testing.assert_allclose(dr, want, atol=1e-10)
    assert dr.max() > 90  # (large angles too)
    _, dp0, dr0 = fk_tcp_errors(robot, qs, tcp, F[:, tcp])
    assert dp0.max() == 0 and dr0.max() < 1e-6


def test_compiled_sphere_centres_equal_the_sphere_model(model):
    """elmp.robot.compiled.sphere_centres (the projection's check) = RobotModel.all_spheres, with
    and without tool spheres; and RobotModel.frames without gradient (the compiled FK) equals the
    differentiable chain."""
    from elmp.robot.compiled import fk_frames, sphere_centres

    robot = model.robot
    qs = np.random.default_rng(6).uniform(robot.lower, robot.upper, (16, robot.dof))
    tool = np.random.default_rng(7).normal(scale=0.1, size=(16, 5, 4))
    q = torch.as_tensor(qs)
    with torch.no_grad():
        fast = model.frames(q)
    with torch.enable_grad():
        chain = model.frames(q)
    torch.testing.assert_close(fast, chain.detach(), atol=1e-12, rtol=0)
    want, _ = model.all_spheres(chain.detach(), torch.as_tensor(tool))
    F = fk_frames(robot, qs)
    sp = model.spheres
    got = sphere_centres(F, sp.frame, sp.centres, model.tcp_index, tool)
    np.testing.assert_allclose(got, want.numpy(), atol=1e-12)
    arm = sphere_centres(F, sp.frame, sp.centres, model.tcp_index)
    np.testing.assert_allclose(arm, want.numpy()[:, : model.num_robot_spheres], atol=1e-12)
