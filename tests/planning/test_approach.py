"""Near-contact goals: the pre-goal back-offs (exact displacements), and a goal whose approach axis
is blocked behind the gripper is reached by backing off another way, with a tail the mesh checker
finds free."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from elmp.planning.approach import BACKOFFS, _backoff, approach
from elmp.robot.model import robot_model
from elmp.robot.sphere_checker import SphereChecker
from elmp.verification.collision import check_configurations


@pytest.mark.parametrize("how", BACKOFFS)
def test_backoffs_move_the_tcp_exactly(how):
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    T = np.eye(4)
    T[:3, :3] = q * np.sign(np.linalg.det(q))
    T[:3, 3] = [0.4, -0.1, 0.5]
    out = _backoff(T, how, 0.07)
    assert np.array_equal(out[:3, :3], T[:3, :3])
    want = {"world+z": np.array([0, 0, 0.07])}.get(how)
    if want is None:
        axis = "xyz".index(how[-1])
        want = (-0.07 if how[-2] == "-" else 0.07) * T[:3, axis]
    assert np.allclose(out[:3, 3] - T[:3, 3], want)


@pytest.mark.parametrize("how", ["tcp-z", "tcp+x", "world+z"])
def test_a_near_contact_goal_is_reached_from_a_pre_goal_in_each_direction(h, how):
    """A surface just beyond the fingertips: the goal is free for the mesh checker, inside the
    planners' margin. Backing off in the direction asked gives a pre-goal the planners accept,
    displaced that way, and a tail to the goal that the mesh checker finds free."""
    from elmp.geometry.transforms import matrix_to_quat_np
    from elmp.robot.mesh_checker import mesh_checker

    m = robot_model(torch.float64)
    T = m.tcp(m.frames(torch.as_tensor(h.Q1[None]))).numpy()[0]
    quat = matrix_to_quat_np(T[:3, :3]).tolist()
    c = mesh_checker()
    for gap in np.arange(0.001, 0.02, 0.001):
        surface = {"type": "box", "name": "surface", "center": (T[:3, 3] + (gap + 0.02) * T[:3, 2]).tolist(),
                   "quaternion": quat, "half_extents": [0.06, 0.06, 0.02]}  # fmt: skip
        p = h.problem([surface], goal_configuration=True)
        if not c.check(h.Q1, p.scene, None).env:
            break
    assert not SphereChecker(p.scene, None).valid(h.Q1)
    res = approach(p, h.Q1, robot_model(), backoffs=(how,))
    assert res is not None
    sub, tail = res
    pre = np.asarray(sub.goal_configuration)
    assert SphereChecker(p.scene, None).valid(pre) and np.allclose(tail[-1], h.Q1)
    env, slf, _ = check_configurations(p, np.concatenate([pre[None], tail]))
    assert not env.any() and not slf.any()
    moved = np.asarray(sub.target.position) - T[:3, 3]
    unit = moved / np.linalg.norm(moved)
    want = {"tcp-z": -T[:3, 2], "tcp+x": T[:3, 0], "world+z": np.array([0.0, 0.0, 1.0])}[how]
    assert unit @ want > 0.999
    with pytest.raises(ValueError, match="unknown back-off"):
        approach(p, h.Q1, robot_model(), backoffs=("sideways",))


def _surface_problem(h, start_at_goal: bool = False, sphere_margin: float | None = None):
    """h.Q1's fingertips 1-20 mm from a surface: the first gap the mesh checker accepts (and the
    sphere model at ``sphere_margin``, when given: it covers the meshes, a few mm wider)."""
    from elmp.geometry.transforms import matrix_to_quat_np
    from elmp.robot.mesh_checker import mesh_checker

    m = robot_model(torch.float64)
    T = m.tcp(m.frames(torch.as_tensor(h.Q1[None]))).numpy()[0]
    quat = matrix_to_quat_np(T[:3, :3]).tolist()
    for gap in np.arange(0.001, 0.02, 0.001):
        surface = {"type": "box", "name": "surface", "center": (T[:3, 3] + (gap + 0.02) * T[:3, 2]).tolist(),
                   "quaternion": quat, "half_extents": [0.06, 0.06, 0.02]}  # fmt: skip
        p = h.problem([surface], goal_configuration=True)
        if not mesh_checker().check(h.Q1, p.scene, None).env and (
            sphere_margin is None or SphereChecker(p.scene, None, env_margin=sphere_margin).valid(h.Q1)
        ):
            break
    if start_at_goal:  # the start there instead, the goal elsewhere (clear of the surface)
        p = h.problem([surface], start=h.Q1, goal=h.Q0, goal_configuration=True)
    return p


def test_near_contact_plan_relaxes_the_margin_only_when_no_pre_goal_clears_it(h, monkeypatch):
    from elmp.planning import approach as approach_mod
    from elmp.planning.classical import MARGIN_LADDER, near_contact_plan

    p = _surface_problem(h, sphere_margin=0.002)
    assert not SphereChecker(p.scene, None, env_margin=0.01).valid(h.Q1)
    sub, tail, margin, _ = near_contact_plan(p, 0.01)  # a pre-goal clears 1 cm: the margin stays
    assert margin == 0.01 and tail is not None and np.allclose(tail[-1], h.Q1) and sub is not p
    monkeypatch.setattr(approach_mod, "approach", lambda *a, **k: None)  # no pre-goal anywhere
    sub, tail, margin, _ = near_contact_plan(p, 0.01)
    assert sub is p and tail is None and margin in MARGIN_LADDER
    assert SphereChecker(p.scene, None, env_margin=margin).valid(h.Q1)  # the largest that accepts it
    larger = [m for m in MARGIN_LADDER if m > margin]
    assert all(not SphereChecker(p.scene, None, env_margin=m).valid(h.Q1) for m in larger)


def test_near_contact_plan_relaxes_the_margin_for_a_start_inside_it(h):
    from elmp.planning.classical import MARGIN_LADDER, near_contact_plan

    p = _surface_problem(h, start_at_goal=True, sphere_margin=0.002)
    assert not SphereChecker(p.scene, None, env_margin=0.01).valid(h.Q1)
    sub, tail, margin, _ = near_contact_plan(p, 0.01)
    assert margin in MARGIN_LADDER and SphereChecker(p.scene, None, env_margin=margin).valid(h.Q1)
    assert sub is p and tail is None


def test_rrtconnect_plans_a_start_inside_the_margin_and_the_path_is_verified(h):
    """The OMPL planner takes the relaxed margin per problem (its workers get it with the task)."""
    import elmp

    p = _surface_problem(h, start_at_goal=True, sphere_margin=0.002)
    [t] = elmp.plan_many([p], planner="rrtconnect")
    assert t.extras["status"] == "ok" and t.extras["planning_env_margin"] in (0.005, 0.002, 0.0)
    assert np.allclose(t.configurations[0], h.Q1)


def test_a_goal_only_the_spheres_call_self_colliding_is_planned_with_those_pairs_left_out():
    """The sphere model is conservative: a large tool's spheres can overlap the forearm's at a
    goal the meshes find free. Such pairs are left out of the planning checks for that problem,
    RRTConnect then plans it, and the mesh-checked path is a verified success."""
    from pathlib import Path

    import elmp
    from elmp.planning.classical import near_contact_plan, sphere_false_self_collisions
    from elmp.problems.io import load_problems
    from elmp.robot.mesh_checker import mesh_checker

    [p] = load_problems(str(Path(__file__).parents[1] / "fixtures" / "false_self_collision.json")).problems
    goal = np.asarray(p.goal_configuration)
    assert not mesh_checker().check(goal, p.scene, p.tool).self
    plain = SphereChecker(p.scene, p.tool, env_margin=0.0)
    assert plain.clearances(goal)[1] < -0.01  # the spheres overlap by more than a centimetre
    exempt = sphere_false_self_collisions(p)
    assert len(exempt) and {tuple(x) for x in exempt} == {tuple(x) for x in plain.self_violations(goal)}
    assert SphereChecker(p.scene, p.tool, env_margin=0.0, exempt_pairs=exempt).clearances(goal)[1] > 0
    assert len(near_contact_plan(p, 0.01)[3]) == len(exempt)
    [t] = elmp.plan_many([p], planner="rrtconnect")
    assert t.extras["status"] == "ok" and t.extras["success"] and t.extras["sphere_self_pairs_exempt"] == len(exempt)
    assert not any(r.self or r.env for r in mesh_checker().check_many(t.configurations, p.scene, p.tool))


def test_no_exemption_where_the_meshes_collide_too(h):
    from elmp.planning.classical import sphere_false_self_collisions
    from elmp.robot.mesh_checker import mesh_checker

    p = h.problem(goal_configuration=True)
    assert len(sphere_false_self_collisions(p)) == 0  # free under both models
    folded = np.array([0.79, -0.81, -2.66, -3.02, 1.82, 3.42, 0.62])  # the hand in the upper arm
    p = h.problem(start=folded, goal_configuration=True)
    assert len(SphereChecker(p.scene, None).self_violations(folded)) and mesh_checker().check(folded).self
    assert len(sphere_false_self_collisions(p)) == 0


def test_a_start_the_spheres_refuse_at_every_margin_departs_by_a_checked_head(h):
    """A start 1-2 mm from a surface: the mesh checker finds it free, the conservative spheres
    refuse it even at margin 0, so no planner could start there. RRTConnect plans from a pre-start
    (the TCP backed off) and the straight, mesh-checked head from the start is put in front: the
    path starts at the start exactly and is a verified success."""
    import elmp
    from elmp.planning.classical import MARGIN_LADDER, departure

    p = _surface_problem(h, start_at_goal=True)  # the first gap the meshes accept: inside the spheres
    assert all(not SphereChecker(p.scene, None, env_margin=m).valid(h.Q1) for m in MARGIN_LADDER)
    sub, head = departure(p, 0.01)
    assert np.array_equal(head[0], h.Q1) and np.abs(np.diff(head, axis=0)).max() <= 0.02 + 1e-12
    assert SphereChecker(p.scene, None, env_margin=0.0).valid(np.asarray(sub.start))
    assert departure(h.problem([], goal_configuration=True), 0.01) is None  # a free start: nothing to do
    [t] = elmp.plan_many([p], planner="rrtconnect")
    assert t.extras["status"] == "ok" and t.extras["departure"] is True
    assert np.array_equal(t.configurations[0], h.Q1)
