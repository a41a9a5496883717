import numpy as np
import pybullet as pb

from elmp.geometry.primitives import Box, Sphere
from elmp.tools.tool import Tool
from elmp.types import Scene

ROD = Tool("rod", (Box((0.0, 0.0, 0.12), (1.0, 0, 0, 0), (0.01, 0.01, 0.15)),))


def _tcp(model, q):
    import torch

    return model.tcp(model.frames(torch.as_tensor(np.asarray(q)[None])))[0].numpy()


def test_neutral_is_free(robot, checker):
    assert checker.check(robot.neutral).free
    assert checker.check(robot.neutral, None, ROD).free


def test_box_at_the_tcp_collides_and_far_box_does_not(robot, model, checker):
    p = _tcp(model, robot.neutral)[:3, 3]
    # the fingers stand open 4 cm either side of the TCP: a 2 cm ball fits between them, a 5 cm one does not
    between = Scene((Sphere(tuple(p), (1.0, 0, 0, 0), 0.02),))
    assert checker.check(robot.neutral, between).free
    near = Scene((Sphere(tuple(p), (1.0, 0, 0, 0), 0.05),))
    far = Scene((Box((p[0] + 0.6, p[1], p[2]), (1.0, 0, 0, 0), (0.02, 0.02, 0.02)),))
    rep = checker.check(robot.neutral, near)
    assert rep.env and not rep.self
    assert any(body in ("panda_leftfinger", "panda_rightfinger", "panda_hand") for body, _ in rep.env_pairs)
    assert checker.check(robot.neutral, far).free


def test_tool_collides_where_bare_gripper_does_not(robot, model, checker):
    T = _tcp(model, robot.neutral)
    tip = T[:3, :3] @ np.array([0.0, 0.0, 0.25]) + T[:3, 3]
    scene = Scene((Sphere(tuple(tip), (1.0, 0, 0, 0), 0.03),))
    assert checker.check(robot.neutral, scene).free
    rep = checker.check(robot.neutral, scene, ROD)
    assert rep.env and rep.env_pairs[0][0] == "tool[0]"


def test_tool_against_arm_is_self_collision_but_not_against_hand(robot, checker):
    # a tool so long that it reaches back along the arm at a folded configuration
    long_back = Tool("back", (Box((0.0, 0.0, -0.3), (1.0, 0, 0, 0), (0.01, 0.01, 0.25)),))
    rep = checker.check(robot.neutral, None, long_back)
    assert rep.self and all(a.startswith("tool") for a, _ in rep.self_pairs)
    assert all(b not in robot.tool_allowed_links for _, b in rep.self_pairs)
    # a tool that overlaps only the hand and fingers is grasped, not colliding
    in_hand = Tool("in-hand", (Box((0.0, 0.0, -0.02), (1.0, 0, 0, 0), (0.03, 0.1, 0.03)),))
    assert checker.check(robot.neutral, None, in_hand).free


def test_self_collision_agrees_with_pybullet(robot, checker, bullet, random_q):
    """Self-collision of the convex-hull checker vs pybullet's own (convex hull) contacts."""
    cid, body, names = bullet
    pairs = [
        (
            names[checker.links[a]] if checker.links[a] != "panda_link0" else -1,
            names[checker.links[b]] if checker.links[b] != "panda_link0" else -1,
        )
        for a, b in checker.self_pairs
    ]
    agree = 0
    ours = [r.self for r in checker.check_many(random_q)]
    for k, q in enumerate(random_q):
        for j in range(7):
            pb.resetJointState(body, j, q[j], physicsClientId=cid)
        for f in ("panda_leftfinger", "panda_rightfinger"):
            pb.resetJointState(body, names[f], 0.04, physicsClientId=cid)
        hit = any(
            pb.getClosestPoints(body, body, 0.0, linkIndexA=a, linkIndexB=b, physicsClientId=cid)
            and min(c[8] for c in pb.getClosestPoints(body, body, 0.0, linkIndexA=a, linkIndexB=b, physicsClientId=cid))
            < -1e-3
            for a, b in pairs
        )
        near = any(
            pb.getClosestPoints(body, body, 0.002, linkIndexA=a, linkIndexB=b, physicsClientId=cid) for a, b in pairs
        )
        agree += (ours[k] == hit) or (ours[k] and near)
    assert agree / len(random_q) >= 0.97, agree
