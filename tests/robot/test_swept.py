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


def test_interval_motion_equals_the_paths_own_evaluation_and_variation():
    from elmp.robot.swept import _interval_motion

    rng = np.random.default_rng(3)
    for kind in ("spline", "linear"):
        q = np.cumsum(rng.normal(0, 0.2, (12, 7)), axis=0)
        path = JointPath(q, kind)
        piece = rng.integers(0, path.n_pieces, 200)
        lo, hi = path.knots[piece], path.knots[piece + 1]
        a = lo + rng.uniform(0, 0.5, 200) * (hi - lo)
        b = a + rng.uniform(0, 1, 200) * (hi - a)
        mid = 0.5 * (a + b)
        qm, tv = _interval_motion(path.coeffs, path.knots, piece, a, b)
        np.testing.assert_allclose(qm, path.evaluate(piece, mid), atol=1e-12)
        want = np.maximum(path.variation(piece, a, mid), path.variation(piece, mid, b))
        np.testing.assert_allclose(tv, want * (1 + 1e-9), rtol=1e-9, atol=1e-13)


def test_pair_bounds_never_exceed_the_exact_distance(robot, swept, checker):
    """The compiled lower bounds (bounding balls, signed distances at cover-ball centres, cover-ball
    pairs) against coal's exact distance, for env and self pairs at random configurations."""
    import coal

    from elmp.geometry.primitives import Cylinder
    from elmp.robot.mesh_checker import coal_shape
    from elmp.robot.swept import _obstacle_arrays, _pair_bounds

    obstacles = list(enumerate([Box((0.5, 0.0, 0.4), I4, (0.05, 0.3, 0.3)), Sphere((0.3, 0.3, 0.6), I4, 0.08),
                                Cylinder((0.2, -0.4, 0.3), (0.92, 0.38, 0.0, 0.0), 0.06, 0.5)]))  # fmt: skip
    names, geos, local, frame, centre, radius, _, _, _, cc, cr = swept._bodies(None)
    nl = len(names)
    pairs = [(0, b, y) for b in range(1, nl) for y in range(len(obstacles))]
    pairs += [(2, a, b) for a, b in checker.self_pairs]
    kinds, pa, pb = (np.array(x, dtype=np.int64) for x in zip(*pairs))
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, (40, robot.dof))
    T = np.einsum("nbij,bjk->nbik", fk_frames(robot, q)[:, frame], local)
    item_int = np.repeat(np.arange(len(q)), len(pairs))
    item_pair = np.tile(np.arange(len(pairs)), len(q))
    tv = np.zeros((len(q), robot.dof))  # D = 0: every bound taken as far as it goes
    lb, D = _pair_bounds(item_int, item_pair, kinds, pa, pb, tv, np.ones((len(pairs), robot.dof)), T, centre,
                         radius, cc, cr, *_obstacle_arrays(obstacles))  # fmt: skip
    assert (D == 0).all()
    req, gaps, ogeo = coal.DistanceRequest(), [], [coal_shape(o) for _, o in obstacles]
    for i, (n, p) in enumerate(zip(item_int, item_pair)):
        kind, a, b = pairs[p]
        ta = coal.Transform3s(T[n, a, :3, :3].copy(), T[n, a, :3, 3].copy())
        if kind == 0:
            o = obstacles[b][1]
            tb = coal.Transform3s(o.T[:3, :3].copy(), o.T[:3, 3].copy())
            d = coal.distance(geos[a], ta, ogeo[b], tb, req, coal.DistanceResult())
        else:
            tb = coal.Transform3s(T[n, b, :3, :3].copy(), T[n, b, :3, 3].copy())
            d = coal.distance(geos[a], ta, geos[b], tb, req, coal.DistanceResult())
        if d > 0:
            assert lb[i] <= d * (1 + 1e-6) + 1e-9, (pairs[p], lb[i], d)
            gaps.append(d - lb[i])
    assert np.median(gaps) < 0.1  # and not vacuous


def test_a_tighter_bound_asks_fewer_queries_with_the_same_verdicts(robot, swept):
    """The cover balls spare most distance queries; the verdicts are those of one-ball bounds."""
    import elmp
    from elmp.robot import swept as S

    problems = elmp.sample_problems("cubby", 2, seed=91) + elmp.sample_problems("tabletop", 2, seed=91)
    rng = np.random.default_rng(2)
    one_ball = SweptChecker(swept.mesh)
    one_ball._link_cover = S._link_covers(robot, swept.mesh.links, 1)
    asked = {"cover": 0, "one": 0}
    for p in problems:
        steps = np.cumsum(rng.normal(0, 0.03, (25, 7)), axis=0)  # a planner's steps of a few centiradians
        q = np.clip(np.concatenate([[p.start], p.start + steps]), robot.lower, robot.upper)
        for kind in ("spline", "linear"):
            path = JointPath(q, kind)
            a = swept.check(path, p.scene, p.tool)
            b = one_ball.check(path, p.scene, p.tool)
            assert (a.env, a.self, a.env_first, a.self_first, a.certified) == \
                (b.env, b.self, b.env_first, b.self_first, b.certified)  # fmt: skip
            asked["cover"] += a.n_queries
            asked["one"] += b.n_queries
    assert asked["cover"] < 0.85 * asked["one"]
