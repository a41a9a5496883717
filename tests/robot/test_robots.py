"""Robots as data: description files, the KUKA iiwa of pybullet's data as the second robot, and a
robot of the user's own (a description file in any folder)."""

import os
import shutil

import numpy as np
import pytest

from elmp.errors import InputError
from elmp.robot.description import ROBOTS, get_robot, load_robot, panda, robot_ref, use_robot


@pytest.fixture(scope="module")
def iiwa():
    return get_robot("iiwa7")


def test_the_shipped_robots_are_description_files():
    assert {"panda", "iiwa7"} <= set(ROBOTS) and all(p.endswith(".yaml") for p in ROBOTS.values())
    p = panda()
    assert p.name == "panda" and robot_ref(p) == "panda" and p.analytic_ik == "frankik"
    assert p.tcp == "tcp" and p.gripper_range == (0.0, 0.04)


def test_iiwa_fk_matches_pybullet(iiwa):
    """Our FK of the iiwa's URDF against pybullet's, link by link, on random configurations."""
    import pybullet as pb

    from elmp.robot.compiled import fk_frames

    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(iiwa.urdf_path, useFixedBase=True, physicsClientId=cid)
        names = {pb.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j
                 for j in range(pb.getNumJoints(body, physicsClientId=cid))}  # fmt: skip
        joints = [pb.getJointInfo(body, j, physicsClientId=cid)[1].decode() for j in range(len(names))]
        rng = np.random.default_rng(3)
        for q in rng.uniform(iiwa.lower, iiwa.upper, (5, iiwa.dof)):
            for k, name in enumerate(iiwa.joint_names):
                pb.resetJointState(body, joints.index(name), q[k], physicsClientId=cid)
            F = fk_frames(iiwa, q)[0]
            for link in ("lbr_iiwa_link_3", "lbr_iiwa_link_7"):
                pos, _ = pb.getLinkState(body, names[link], computeForwardKinematics=True, physicsClientId=cid)[4:6]
                np.testing.assert_allclose(F[iiwa.frame_index(link)][:3, 3], pos, atol=1e-5)
            T7, Ttcp = F[iiwa.frame_index("lbr_iiwa_link_7")], F[iiwa.frame_index(iiwa.tcp)]
            np.testing.assert_allclose(Ttcp[:3, 3], T7[:3, 3] + 0.045 * T7[:3, 2], atol=1e-9)  # the flange face
    finally:
        pb.disconnect(cid)


def test_a_robot_of_ones_own_is_a_description_file_anywhere(tmp_path):
    src = ROBOTS["iiwa7"]
    text = open(src).read().replace("name: iiwa7", "name: my-arm")
    import pybullet_data

    urdf = os.path.join(pybullet_data.getDataPath(), "kuka_iiwa", "model.urdf")
    text = text.replace("urdf: pybullet_data/kuka_iiwa/model.urdf", f"urdf: {urdf}")
    path = tmp_path / "my-arm.yaml"
    path.write_text(text)
    r = get_robot(str(path))
    assert r.name == "my-arm" and robot_ref(r) == str(path) and r.dof == 7


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda t: t.replace("name: iiwa7\n", ""), "robot.name"),
        (lambda t: t.replace("velocity: [1.4835,", "velocity: [-1.0,"), "robot.velocity"),
        (lambda t: t.replace("lower: [-2.96705972839,", "lower: [3.5,"), "robot.lower"),
        (lambda t: t.replace("neutral: [0.0, 0.6,", "neutral: [0.6,"), "robot.neutral"),
        (lambda t: t + "colour: orange\n", "robot"),
        (lambda t: t.replace("tcp: {parent: lbr_iiwa_link_7,", "tcp: {parent: no_such_link,"), "robot.tcp_parent"),
        (lambda t: t.replace("urdf: pybullet_data/kuka_iiwa/model.urdf", "urdf: nowhere.urdf"), "robot.urdf"),
        (lambda t: t + "fixed_joints: [a, b]\n", "robot.fixed_joints"),
        (lambda t: t + "gripper: {range: [0.04]}\n", "robot.gripper.range"),
        (lambda t: t + "ik: {free_joint: 7}\n", "robot.ik.free_joint"),
        (lambda t: t + "ik: [frankik]\n", "robot.ik"),
        (lambda t: t.replace("xyz: [0.0, 0.0, 0.045]", "xyz: [0.0, 0.045]"), "robot.tcp.xyz"),
        (
            lambda t: t.replace("gripper_links: [lbr_iiwa_link_7]", "gripper_links: lbr_iiwa_link_7"),
            "robot.gripper_links",
        ),
        (lambda t: t.replace("gripper_links: [lbr_iiwa_link_7]", "gripper_links: [no_link]"), "robot.gripper_links"),
        (lambda t: t.replace("flange: lbr_iiwa_link_7", "flange: no_link"), "robot.flange"),
        (
            lambda t: t.replace("lbr_iiwa_joint_2, lbr_iiwa_joint_3", "lbr_iiwa_joint_2, lbr_iiwa_joint_2"),
            "robot.joints",
        ),
    ],
)
def test_a_bad_description_file_is_refused_naming_the_field(tmp_path, edit, field):
    text = edit(open(ROBOTS["iiwa7"]).read())
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    load_robot.cache_clear()
    with pytest.raises(InputError) as e:
        load_robot(str(path))
    assert e.value.field == field


def test_unknown_robot_names_what_is_known():
    with pytest.raises(InputError, match="known: .*iiwa7.*panda"):
        get_robot("ur5")


def test_iiwa_problems_are_sampled_planned_and_verified(iiwa, tmp_path):
    """The second robot end to end in the library: problems sampled (numerical IK), planned by
    RRTConnect in a warm worker (which rebuilds the robot from its name), verified continuously
    with the iiwa's meshes, and refused to a policy of the Panda."""
    import elmp
    from elmp.planning.registry import get_planner
    from elmp.problems.sampling import sample_problems

    with use_robot(iiwa):
        [p] = sample_problems("tabletop", 1, seed=3)
        q = np.asarray(p.start)
        assert ((q >= iiwa.lower) & (q <= iiwa.upper)).all()
        with pytest.raises(InputError, match="robot 'panda'"):
            get_planner("policy")
    tr = elmp.plan(p, planner="rrtconnect", robot="iiwa7")  # (outside the context: the API's robot=)
    assert tr.extras["success"] and tr.extras["status"] == "ok"
    assert tr.extras["verifier"] == "continuous-spline+linear"
    assert tr.extras["joint_names"][0] == "lbr_iiwa_joint_1"


def test_iiwa_data_bc_and_apg_run_end_to_end(tmp_path):
    """generate-data -> train-bc -> finetune on the iiwa, a few steps each, through the CLI: the
    expert file, both checkpoints and the APG problems are the iiwa's."""
    import torch

    from elmp.cli import main
    from elmp.training.bc import expert_robot

    data, bc, apg = tmp_path / "x.h5", tmp_path / "bc.pt", tmp_path / "apg.pt"
    assert main(["generate-data", "--robot", "iiwa7", "--env", "tabletop", "--n", "2", "--seed", "11",
                 "--out", str(data), "--workers", "1", "--time-limit", "2", "--quiet"]) == 0  # fmt: skip
    assert expert_robot(str(data)) == "iiwa7"
    assert main(["train-bc", "--data", str(data), "--kind", "local", "--goal-q", "--out", str(bc), "--max-steps",
                 "2", "--batch-size", "1", "--val-n", "0", "--threads", "1", "--quiet"]) == 0  # fmt: skip
    assert torch.load(bc, weights_only=True)["robot"] == "iiwa7"
    assert main(["finetune", "--checkpoint", str(bc), "--env", "tabletop", "--out", str(apg), "--max-steps", "1",
                 "--batch-size", "1", "--horizon", "4", "--val-n", "0", "--threads", "1", "--quiet"]) == 0  # fmt: skip
    ck = torch.load(apg, weights_only=True)
    assert ck["robot"] == "iiwa7" and ck["stage"] == "apg"
    shutil.rmtree(tmp_path, ignore_errors=True)
