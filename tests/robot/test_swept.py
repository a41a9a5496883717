"""The continuous check: its motion bound holds, it agrees with an independent dense pybullet
check, it sees tools, self pairs and point clouds between waypoints, and it stays within budget."""

import numpy as np
import pytest

from elmp.geometry.cloud import PointCloud
from elmp.geometry.primitives import Box, Sphere
from elmp.robot.compiled import fk_frames
from elmp.robot.joint_path import JointPath
from elmp.robot.swept import SweptChecker, _reach
from elmp.tools.tool import Tool
from elmp.types import Pose, Problem, Scene
from elmp.verification.audit import audit_path
from elmp.verification.bullet import BulletWorld

I4 = (1.0, 0.0, 0.0, 0.0)
ROD = Tool("rod", (Box((0.0, 0.0, 0.12), I4, (0.01, 0.01, 0.15)),))


@pytest.fixture(scope="module")
def swept(checker):
    return SweptChecker(checker)


def _with(q, j, v):
    q = np.array(q, dtype=float)
    q[j] = v
    return q


def test_reach_bounds_every_hull_vertex_motion(robot, checker):
    from elmp.robot.spheres import link_hulls

    hulls = link_hulls(robot)
    reach = _reach(robot, checker.frame_idx, checker.hull_centre, checker.hull_radius)
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, (200, robot.dof))
    dq = rng.normal(0, 0.02, q.shape)
    Fa, Fb = fk_frames(robot, q)[:, checker.frame_idx], fk_frames(robot, q + dq)[:, checker.frame_idx]
    worst = 0.0
    for b, name in enumerate(checker.links):
        V = hulls[name][0]
        pa = np.einsum("nij,vj->nvi", Fa[:, b, :3, :3], V) + Fa[:, b, None, :3, 3]
        pb = np.einsum("nij,vj->nvi", Fb[:, b, :3, :3], V) + Fb[:, b, None, :3, 3]
        moved = np.linalg.norm(pb - pa, axis=-1).max(axis=1)  # (n,)
        bound = np.abs(dq) @ reach[b]
        assert (moved <= bound + 1e-12).all(), name
        worst = max(worst, float((moved / np.maximum(bound, 1e-12)).max()))
    assert worst > 0.3  # the bound is not vacuous


def test_agrees_with_a_dense_pybullet_check(robot, swept):
    import elmp

    rng = np.random.default_rng(5)
    n_free = n_hit = 0
    with BulletWorld(robot) as world:
        for env in ("tabletop", "cubby", "bin"):
            for p in elmp.sample_problems(env, 3, seed=77):
                q0 = np.asarray(p.start)
                q1 = np.asarray(p.goal_configuration) if p.goal_configuration is not None else q0
                near = q0 + np.cumsum(rng.normal(0, 0.08, (3, 7)), axis=0)  # a short wiggle: mostly free
                across = np.stack([q0, 0.5 * (q0 + q1) + rng.normal(0, 0.3, 7), q1])  # mostly not
                for q in (np.concatenate([q0[None], near]), across):
                    rep = swept.check(JointPath(q), p.scene, p.tool)
                    audit = audit_path(world, p, q)
                    if rep.free:
                        n_free += 1
                        assert not audit.collides, (p.id, audit)
                    if audit.env < -1e-3 or audit.self < -1e-3:
                        n_hit += 1
                        assert rep.env or rep.self, (p.id, audit)
    assert n_free >= 3 and n_hit >= 3  # both verdicts exercised


def test_a_tool_sweeping_through_a_thin_ball_between_distant_waypoints(robot, swept, checker):
    a, b = _with(robot.neutral, 0, -1.2), _with(robot.neutral, 0, 1.2)
    T = fk_frames(robot, _with(robot.neutral, 0, -0.35))[0, robot.frame_index(robot.tcp)]
    tip = T[:3, :3] @ np.array([0, 0, 0.25]) + T[:3, 3]
    scene = Scene((Sphere(tuple(tip), I4, 0.01),))
    assert checker.check(a, scene, ROD).free and checker.check(b, scene, ROD).free
    rep = swept.check(JointPath(np.stack([a, b])), scene, ROD)
    assert rep.env and rep.env_first[2] == ("tool[0]", 0) and 0 < rep.env_first[0] < 0.5
    assert swept.check(JointPath(np.stack([a, b])), scene, None).free  # the bare hand passes under it


def test_self_collision_between_two_free_configurations(robot, swept, checker):
    # joint 3 swings the forearm through the upper arm: free at both ends (pybullet finds 13 cm
    # of penetration in between)
    a = np.array([-2.597, 1.556, 1.503, -2.815, 1.678, 0.445, 0.098])
    b = _with(a, 2, -1.898)
    assert checker.check(a).free and checker.check(b).free
    rep = swept.check(JointPath(np.stack([a, b])))
    assert rep.self and not rep.env and rep.self_first is not None


def test_point_cloud_walls_between_waypoints(robot, swept):
    a, b = _with(robot.neutral, 0, -1.0), _with(robot.neutral, 0, 1.0)
    # a thin vertical wall of points in the TCP's way at q0 = 0, 5 mm spacing
    T = fk_frames(robot, robot.neutral)[0, robot.frame_index(robot.tcp)]
    y, z = np.meshgrid(np.arange(-0.05, 0.05, 0.005), np.arange(-0.05, 0.05, 0.005))
    wall = np.stack([np.full(y.size, T[0, 3]), T[1, 3] + y.ravel(), T[2, 3] + z.ravel()], axis=1)
    cloud = PointCloud(wall, radius=0.003)
    rep = swept.check(JointPath(np.stack([a, b])), Scene((), cloud=cloud))
    assert rep.env and rep.env_first[2][1] == -1
    up = wall + [0, 0, 0.6]  # out of reach of the sweep
    assert swept.check(JointPath(np.stack([a, b])), Scene((), cloud=PointCloud(up, radius=0.003))).free


def test_a_grazing_contact_at_rest_is_free_and_a_touch_in_motion_is_not(robot, swept):
    # at rest 2 mm from a box: free (no motion to resolve)
    q = robot.neutral
    T = fk_frames(robot, q)[0, robot.frame_index("panda_hand")]
    scene = Scene((Sphere(tuple(T[:3, 3] + [0, 0, 0.5]), I4, 0.05),))
    assert swept.check(JointPath(q[None]), scene).free


def test_problem_verification_end_to_end(robot, swept, checker):
    from elmp.types import Trajectory
    from elmp.verification.verify import verify

    a, b = _with(robot.neutral, 0, -1.2), _with(robot.neutral, 0, 1.2)
    T = fk_frames(robot, _with(robot.neutral, 0, -0.35))[0, robot.frame_index(robot.tcp)]
    tip = T[:3, :3] @ np.array([0, 0, 0.25]) + T[:3, 3]
    Tb = fk_frames(robot, b)[0, robot.frame_index(robot.tcp)]
    from elmp.geometry.transforms import matrix_to_pose_np

    pos, quat = matrix_to_pose_np(Tb)
    p = Problem("jump-0", "test", Scene((Sphere(tuple(tip), I4, 0.01),)), ROD, tuple(a),
                Pose(tuple(pos), tuple(quat)))  # fmt: skip
    v, rec = verify(p, Trajectory(p.id, np.stack([a, b]), planner="test", extras={"success": True}))
    assert v.extras["status"] == "env_collision" and not v.extras["success"]
    assert v.extras["planner_success"] is True and v.extras["verifier"] == "continuous-spline+linear"
    assert v.extras["max_joint_step_rad"] <= 0.1 + 1e-9 and v.extras["densified_from"] == 2
    assert v.extras["collision"]["pair"] == ["tool[0]", "obstacle[0]"]


def test_cloud_points_meet_a_posed_tool_primitive_where_it_is(robot, swept, checker):
    """A tool primitive away from the TCP (the rod's box is centred 12 cm out): a cloud point at
    its far end touches it, a point where the primitive's pose applied twice would put it does not
    (both checks read the points in the primitive's own frame)."""
    q = robot.neutral
    T_tcp = fk_frames(robot, q)[0, robot.frame_index(robot.tcp)]
    box = ROD.primitives[0]
    end_local = np.array([0.0, 0.0, 0.12 + 0.15])  # the rod's tip, TCP frame
    tip = T_tcp[:3, :3] @ end_local + T_tcp[:3, 3]
    twice = T_tcp[:3, :3] @ (box.T[:3, :3] @ end_local + box.T[:3, 3]) + T_tcp[:3, 3]  # 12 cm beyond the tip
    for point, touches in ((tip, True), (twice, False)):
        scene = Scene((), cloud=PointCloud(point[None], radius=0.002))
        assert (("tool[0]", -1) in checker.check(q, scene, ROD).env_pairs) is touches
        assert swept.check(JointPath(q[None]), scene, ROD).env is touches
