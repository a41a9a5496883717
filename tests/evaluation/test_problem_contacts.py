"""A problem's own gripper opening and allowed contacts, honoured by every check (configurations,
the continuous path check, the planners' context, the viewer)."""

import numpy as np
import pytest

from elmp.errors import InputError
from elmp.geometry.primitives import Box
from elmp.geometry.transforms import matrix_to_pose_np
from elmp.robot.compiled import fk_frames
from elmp.robot.description import default_robot, gripper_variant, panda, robot_for, use_robot
from elmp.types import Pose, Problem, Scene
from elmp.verification.collision import check_configurations, check_trajectory, problem_checker

FINGERS = [["panda_leftfinger", "object"], ["panda_rightfinger", "object"]]


def _between_the_fingers(half_width: float, half_height: float = 0.01, **extras) -> Problem:
    """A box held between the fingers at the neutral configuration: 2 cm deep, ``half_width``
    wide along the fingers' axis (they stand ±4 cm from the TCP by default), ``half_height``
    along the TCP's z (towards the hand)."""
    r = panda()
    q = r.neutral
    T = fk_frames(r, q[None])[0][r.frame_index(r.tcp)]
    c, quat = matrix_to_pose_np(T)
    box = Box(tuple(c), tuple(quat), (0.01, half_width, half_height), "object")
    return Problem("p", "external/test", Scene((box,)), None, tuple(q), Pose.from_matrix(T), extras=extras)


def test_gripper_variant_moves_only_the_fingers():
    r = panda()
    wide = gripper_variant(r, 0.065)
    assert wide is gripper_variant(r, 0.065) and gripper_variant(r, 0.04) is r
    assert r.gripper_opening == 0.04 and wide.gripper_opening == 0.065
    q = r.neutral[None]
    a, b = fk_frames(r, q)[0], fk_frames(wide, q)[0]
    li, ri = r.frame_index("panda_leftfinger"), r.frame_index("panda_rightfinger")
    assert np.linalg.norm(a[li, :3, 3] - a[ri, :3, 3]) == pytest.approx(0.08)
    assert np.linalg.norm(b[li, :3, 3] - b[ri, :3, 3]) == pytest.approx(0.13)
    others = [i for i in range(len(r.frame_names)) if i not in (li, ri)]
    np.testing.assert_array_equal(a[others], b[others])
    p = _between_the_fingers(0.05, gripper_opening=0.065)
    assert robot_for(p) is wide and robot_for(_between_the_fingers(0.05)) is default_robot()
    assert problem_checker(p).robot is wide
    with use_robot(robot_for(p)):
        assert default_robot() is wide


def test_an_object_between_wider_fingers_is_free_and_a_path_around_it_too():
    tight, wide = _between_the_fingers(0.05), _between_the_fingers(0.05, gripper_opening=0.065)
    q = np.asarray(tight.start)[None]
    env, _, rep = check_configurations(tight, q)
    assert env[0] and {b for b, _ in rep[0].env_pairs} == {"panda_leftfinger", "panda_rightfinger"}
    env, slf, _ = check_configurations(wide, q)
    assert not env[0] and not slf[0]
    path = np.stack([tight.start, np.asarray(tight.start) + 0.01])  # a 1 cm joint step: the fingers drag along
    assert not check_trajectory(tight, path).free
    # continuously: the same step with the wide fingers sweeps through the box only if it moves them into it
    col = check_trajectory(wide, np.stack([wide.start, wide.start]))
    assert col.free and col.certified


def test_allowed_contacts_exempt_exactly_the_pairs_named():
    grasp = _between_the_fingers(0.05, allowed_contacts=FINGERS)
    q = np.asarray(grasp.start)[None]
    env, _, _ = check_configurations(grasp, q)
    assert not env[0]
    assert check_trajectory(grasp, np.stack([grasp.start, np.asarray(grasp.start) + 0.005])).free
    one = _between_the_fingers(0.05, allowed_contacts=FINGERS[:1])  # the other finger still counts
    env, _, rep = check_configurations(one, q)
    assert env[0] and {b for b, _ in rep[0].env_pairs} == {"panda_rightfinger"}
    assert not check_trajectory(one, np.stack([one.start, one.start])).free
    anything = _between_the_fingers(0.05, allowed_contacts=[["object", "*"]])
    assert not check_configurations(anything, q)[0][0]
    # a wide box also touches the hand: allowing the fingers does not allow the hand
    big = _between_the_fingers(0.05, 0.12, allowed_contacts=FINGERS)
    env, _, rep = check_configurations(big, q)
    assert env[0] and "panda_hand" in {b for b, _ in rep[0].env_pairs}


@pytest.mark.parametrize("extras, field", [
    ({"gripper_opening": -0.01}, "problem.gripper_opening"), ({"gripper_opening": 0.5}, "problem.gripper_opening"),
    ({"gripper_opening": "wide"}, "problem.gripper_opening"),
    ({"allowed_contacts": [["a"]]}, "problem.allowed_contacts[0]"),
    ({"allowed_contacts": "all"}, "problem.allowed_contacts"),
    ({"allowed_contacts": [["a", ""]]}, "problem.allowed_contacts[0]"),
])  # fmt: skip
def test_bad_problem_keys_are_named(extras, field):
    d = {**_between_the_fingers(0.05).to_dict(), **extras}
    with pytest.raises(InputError) as e:
        Problem.from_dict(d)
    assert e.value.field == field


def test_the_viewer_draws_the_fingers_where_the_problem_holds_them():
    from elmp.viz.scene_data import robot_visual, view_data

    vis = robot_visual()
    li = vis.frame_names.index("panda_leftfinger")
    a = view_data(_between_the_fingers(0.05)).frames[0, li, :3, 3]
    b = view_data(_between_the_fingers(0.05, gripper_opening=0.065)).frames[0, li, :3, 3]
    assert np.linalg.norm(a - b) == pytest.approx(0.025, abs=1e-9)
