"""Trajectory collision checks: interpolation, env / self / tool collisions found by the
continuous check of a trajectory's executed path, and the checker-agreement helper."""

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.evaluation.agreement import Confusion, agreement
from elmp.geometry.primitives import Box, Sphere
from elmp.tools.tool import Tool
from elmp.types import Pose, Problem, Scene
from elmp.verification.bullet import BulletWorld
from elmp.verification.collision import check_configurations, check_trajectory, interpolate

ROD = Tool("rod", (Box((0.0, 0.0, 0.12), (1.0, 0, 0, 0), (0.01, 0.01, 0.15)),))
#: hand folded back onto links 1/2 (pybullet finds 7 cm of penetration)
SELF_COLLIDING = np.array([2.4, 0.92, -1.58, -3.03, 0.22, 0.22, 2.54])
I4 = (1.0, 0.0, 0.0, 0.0)


def frames(model, q):
    return model.frames(torch.as_tensor(np.atleast_2d(q), dtype=torch.float64))[0].numpy()


def problem(robot, obstacles=(), tool=None, start=None):
    start = robot.neutral if start is None else start
    return Problem("test-0", "test", Scene(tuple(obstacles)), tool, tuple(start), Pose((0.5, 0.0, 0.5)))


def with_joint(q, j, v):
    q = np.array(q, dtype=float)
    q[j] = v
    return q


# --------------------------------------------------------------------------- interpolation
def test_interpolate_keeps_waypoints_and_adds_two_per_segment(random_q):
    q = random_q[:4]
    qi = interpolate(q)
    assert qi.shape == (10, 7)
    np.testing.assert_array_equal(qi[::3], q)
    np.testing.assert_allclose(qi[1], q[0] + (q[1] - q[0]) / 3)
    np.testing.assert_allclose(qi[5], q[1] + 2 * (q[2] - q[1]) / 3)
    assert interpolate(q, 5).shape == (16, 7)
    np.testing.assert_array_equal(interpolate(q, 1), q)
    np.testing.assert_array_equal(interpolate(q[:1]), q[:1])


@pytest.mark.parametrize(
    "configs, factor, field",
    [
        (np.zeros(7), 3, "configs"),
        (np.zeros((0, 7)), 3, "configs"),
        (np.array([[0.0] * 7, [0.0, 0, np.nan, 0, 0, 0, 0]]), 3, "configs[1][2]"),
        ([["a"] * 7], 3, "configs"),
        (np.zeros((2, 7)), 0, "factor"),
        (np.zeros((2, 7)), 2.5, "factor"),
        (np.zeros((2, 7)), True, "factor"),
    ],
)
def test_interpolate_rejects_bad_input(configs, factor, field):
    with pytest.raises(InputError) as e:
        interpolate(configs, factor)
    assert e.value.field == field


def test_check_trajectory_rejects_wrong_joint_count(robot, checker):
    with pytest.raises(InputError) as e:
        check_trajectory(problem(robot), np.zeros((3, 6)), checker)
    assert e.value.field == "configs" and "7 joint values" in str(e.value)


# --------------------------------------------------------------------------- env / self / tool
def test_free_trajectory(robot, checker):
    q = np.stack([robot.neutral, with_joint(robot.neutral, 0, 0.5)])
    col = check_trajectory(problem(robot), q, checker)
    assert col.free and col.certified and col.method == "continuous-spline+linear" and col.n_checked >= 1
    assert col.first_env_index is None and col.first_self_index is None
    assert col.env_pairs == () and col.self_pairs == ()


def test_box_around_link4_is_an_env_collision_from_the_waypoint_it_reaches(robot, model, checker):
    p4 = frames(model, robot.neutral)[robot.frame_index("panda_link4"), :3, 3]
    # a padding obstacle first: reported indices must be into scene.obstacles, padding included
    obstacles = (Box((0, 0, 0), I4, (0.0, 0.0, 0.0)), Box(tuple(p4), I4, (0.06, 0.06, 0.06)))
    far = with_joint(robot.neutral, 0, 1.5)
    q = np.stack([far, far, robot.neutral])
    col = check_trajectory(problem(robot, obstacles, start=q[0]), q, checker)
    assert col.env and not col.self
    assert "panda_link4" in col.env_bodies and col.env_obstacles == (1,)
    assert col.n_env_configurations >= 1 and col.factor == 1
    assert col.first_env_index == 1  # on the segment that follows waypoint 1 (0 and 1 are the same)
    assert 0.0 < col.first_env_s <= 1.0
    assert not col.tool


def test_tool_stuck_into_an_obstacle_collides_only_with_the_tool(robot, model, checker):
    T = frames(model, robot.neutral)[robot.frame_index(robot.tcp)]
    tip = T[:3, :3] @ np.array([0.0, 0.0, 0.25]) + T[:3, 3]
    ball = (Sphere(tuple(tip), I4, 0.03),)
    q = np.stack([with_joint(robot.neutral, 0, 0.8), robot.neutral])
    bare = check_trajectory(problem(robot, ball, start=q[0]), q, checker)
    assert bare.free
    held = check_trajectory(problem(robot, ball, ROD, start=q[0]), q, checker)
    assert held.env and not held.self
    assert held.env_bodies == ("tool[0]",) and held.env_obstacles == (0,)
    assert held.tool_env and held.tool and held.first_env_index == 0


def test_self_colliding_configuration(robot, checker):
    q = np.stack([robot.neutral, SELF_COLLIDING])
    col = check_trajectory(problem(robot), q, checker)
    assert col.self and not col.env
    assert col.first_self_index == 0
    assert any("panda_hand" in pair for pair in col.self_pairs)
    with BulletWorld(robot) as world:  # an independent opinion
        world.set_problem(None, None)
        _, s = world.distances(SELF_COLLIDING[None])
    assert s[0] < -0.02


def test_continuous_check_catches_what_3x_interpolation_misses(robot, model, checker):
    a, b = with_joint(robot.neutral, 0, -0.9), with_joint(robot.neutral, 0, 0.9)
    # a small ball where the TCP passes a sixth of the way along: 0.3 rad (about 9 cm of TCP
    # travel) from every configuration of the 3x interpolation
    mid = frames(model, with_joint(robot.neutral, 0, -0.6))[robot.frame_index(robot.tcp), :3, 3]
    pr = problem(robot, (Sphere(tuple(mid), I4, 0.03),), start=a)
    env3, self3, _ = check_configurations(pr, interpolate(np.stack([a, b]), 3), checker)
    assert not env3.any() and not self3.any()
    col = check_trajectory(pr, np.stack([a, b]), checker)
    assert col.env and col.first_env_index == 0 and col.first_env_pair[1] == 0
    assert 0.0 < col.first_env_s < 0.5
    # the same path on both sides of the ball misses nothing either way
    pr_b = problem(robot, pr.scene.obstacles, start=b)
    assert check_trajectory(pr_b, np.stack([b, with_joint(robot.neutral, 0, 0.2)]), checker).free


def test_repeated_waypoints_are_one_piece(robot, checker):
    q = np.stack([with_joint(robot.neutral, 0, 0.4)] + [robot.neutral] * 10)
    col = check_trajectory(problem(robot, start=q[0]), q, checker)
    assert col.free and col.certified


def test_an_exhausted_budget_is_not_a_verdict(robot, model, checker):
    p4 = frames(model, robot.neutral)[robot.frame_index("panda_link4"), :3, 3]
    box = Box(tuple(p4 + [0.2, 0, 0]), I4, (0.05, 0.05, 0.05))
    pr = problem(robot, (box,), start=with_joint(robot.neutral, 0, -1.0))
    q = np.stack([with_joint(robot.neutral, 0, -1.0), with_joint(robot.neutral, 0, 1.0)])
    col = check_trajectory(pr, q, checker, max_queries=1)
    assert not col.certified and not col.free
    assert check_trajectory(pr, q, checker, deadline=0.0).certified is False


# --------------------------------------------------------------------------- agreement
def test_confusion_counts():
    c = Confusion.of(np.array([0, 0, 1, 1, 1], bool), np.array([0, 1, 0, 1, 1], bool))
    assert (c.free_free, c.free_hit, c.hit_free, c.hit_hit) == (1, 1, 1, 2)
    assert c.n == 5 and c.agreement == pytest.approx(0.6)
    assert c.missed == pytest.approx(1 / 3) and c.false_alarm == pytest.approx(0.5)


def test_agreement_of_mesh_sphere_and_pybullet(robot, model, checker, random_q):
    p4 = frames(model, robot.neutral)[robot.frame_index("panda_link4"), :3, 3]
    table = Box((0.5, 0.0, 0.2), I4, (0.3, 0.6, 0.2))
    pr = problem(robot, (table, Box(tuple(p4), I4, (0.05, 0.05, 0.05))), ROD)
    states = np.concatenate([random_q[:40], SELF_COLLIDING[None], robot.neutral[None]])
    rep = agreement([pr], [states], checker, model, numba=False)
    assert rep.n == 42 and set(rep.checkers) == {"mesh", "sphere", "bullet"}
    assert rep.env["mesh"][-1] and rep.self_["mesh"][-2]
    for other, kind in (("bullet", "env"), ("bullet", "self"), ("sphere", "env")):
        c = rep.confusion(other, kind)
        assert c.n == 42 and c.agreement >= 0.9, (other, kind, c)
    # spheres cover the meshes: they miss almost nothing the mesh checker finds, but flag more
    # (the link5 / link7 sphere pair overlaps at many wrist angles where the meshes are apart)
    assert rep.confusion("sphere", "env").hit_free <= 1
    s = rep.confusion("sphere", "self")
    assert s.hit_free <= 1 and s.hit_hit >= 1
    assert np.all(rep.bullet_env[rep.env["bullet"]] < 0)
    with pytest.raises(InputError):
        agreement([pr], [states, states], checker, model)
    with pytest.raises(InputError):
        rep.confusion("bullet", "joint")


def test_a_path_that_is_no_motion_of_the_problem_is_invalid(robot, checker):
    """A path from another start, or through a joint beyond its limits, is no verified motion of
    the problem, collision-free or not."""
    q = np.stack([robot.neutral, with_joint(robot.neutral, 0, 0.5)])
    other = check_trajectory(problem(robot, start=with_joint(robot.neutral, 0, robot.neutral[0] + 0.1)), q, checker)
    assert not other.free and "starts 0.1" in other.invalid and "panda_joint1" in other.invalid
    beyond = np.stack([robot.neutral, with_joint(robot.neutral, 6, robot.upper[6] + 0.5)])
    col = check_trajectory(problem(robot), beyond, checker)
    assert not col.free and "outside" in col.invalid
    assert check_trajectory(problem(robot), q, checker).free
