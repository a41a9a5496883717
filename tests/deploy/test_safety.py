"""The safety filter: each class of bad command is refused with its reason and the robot holds; good
commands pass; the escape rule; bad input and configuration raise InputError naming the field."""

import numpy as np
import pytest
import torch

from elmp.deploy.safety import (
    COLLISION,
    JOINT_LIMITS,
    NON_FINITE,
    OK,
    SELF_COLLISION,
    VELOCITY,
    SafetyConfig,
    SafetyFilter,
)
from elmp.errors import InputError
from elmp.geometry.primitives import Box
from elmp.robot.description import PANDA_VELOCITY
from elmp.robot.model import RobotModel
from elmp.tools.tool import Tool

DT = 1.0 / 30
Q = np.array([-0.018, -0.760, 0.020, -2.342, 0.030, 1.541, 0.753])
ROD = Tool("rod", (Box((0.0, 0.0, 0.12), (1.0, 0, 0, 0), (0.01, 0.01, 0.12)),))
#: hand folded back onto links 1/2 (tests/evaluation/test_collision.py)
SELF_COLLIDING = np.array([2.4, 0.92, -1.58, -3.03, 0.22, 0.22, 2.54])
FAR_CLOUD = np.random.default_rng(0).uniform([1.5, -1.0, 0.0], [2.0, 1.0, 1.0], (500, 3))  # out of reach


@pytest.fixture(scope="module")
def model():
    torch.set_num_threads(1)
    return RobotModel()


def tcp(model, q):
    return model.tcp(model.frames(torch.as_tensor(q[None], dtype=model.dtype)))[0].double().numpy()


def assert_held(d, q, reason):
    assert not d.approved and d.held and d.reason == reason, (d.reason, d.detail)
    np.testing.assert_array_equal(d.command, q)
    assert d.detail


def test_a_good_command_passes(model):
    f = SafetyFilter(model, DT, ROD, cloud=FAR_CLOUD)
    qn = Q + 0.9 * PANDA_VELOCITY * DT * np.sign(np.arange(7) - 3.5)  # 90 % of every joint's speed limit
    d = f.check(Q, qn)
    assert d.approved and d.reason == OK and not d.held
    np.testing.assert_array_equal(d.command, qn)
    assert 0.3 < d.clearance < np.inf and d.self_clearance > 0


def test_non_finite_command_is_refused(model):
    f = SafetyFilter(model, DT)
    for bad in (np.nan, np.inf, -np.inf):
        qn = Q.copy()
        qn[4] = bad
        d = f.check(Q, qn)
        assert_held(d, Q, NON_FINITE)
        assert "panda_joint5" in d.detail


def test_joint_limit_violation_is_refused(model):
    f = SafetyFilter(model, DT)
    q = Q.copy()
    q[3] = -0.08  # j4's upper limit is -0.0698
    qn = q.copy()
    qn[3] = -0.06  # a small step, over the limit
    d = f.check(q, qn)
    assert_held(d, q, JOINT_LIMITS)
    assert "panda_joint4" in d.detail
    qn[3] = -0.0698  # on the limit is fine
    assert f.check(q, qn).approved


def test_velocity_violation_is_refused(model):
    f = SafetyFilter(model, DT)
    limit = PANDA_VELOCITY * DT  # rad per control period: 0.0725 (j1-4), 0.087 (j5-7)
    for j in (1, 5):
        qn = Q.copy()
        qn[j] += 1.05 * limit[j]
        d = f.check(Q, qn)
        assert_held(d, Q, VELOCITY)
        assert f"panda_joint{j + 1}" in d.detail
        qn[j] = Q[j] + 0.95 * limit[j]
        assert f.check(Q, qn).approved
    slow = SafetyFilter(model, DT, config=SafetyConfig(velocity_scale=0.5))
    qn = Q.copy()
    qn[0] += 0.6 * limit[0]
    assert slow.check(Q, qn).reason == VELOCITY and f.check(Q, qn).approved
    # the same step over a longer control period is slow enough
    assert SafetyFilter(model, 2 * DT).check(Q, Q + 1.5 * limit).approved


def test_collision_with_the_cloud_is_refused(model):
    qn = Q.copy()
    qn[0] += 0.05
    T = tcp(model, qn)
    tip = T[:3, 3] + 0.2 * T[:3, 2]  # on the rod, near its tip, where q_next puts it
    cloud = np.concatenate([FAR_CLOUD, tip[None] + 0.002 * np.random.default_rng(1).standard_normal((20, 3))])
    d = SafetyFilter(model, DT, ROD, cloud=cloud).check(Q, qn)
    assert_held(d, Q, COLLISION)
    assert d.clearance < 0
    # the bare gripper does not reach the tip: the rod's spheres are what collide
    assert SafetyFilter(model, DT, None, cloud=cloud).check(Q, qn).approved
    # a margin turns near misses into refusals; an empty cloud knows of no obstacle
    near = tip + 0.05 * T[:3, 2]
    f = SafetyFilter(model, DT, ROD, cloud=near[None])
    assert f.check(Q, qn).approved
    wide = SafetyFilter(model, DT, ROD, SafetyConfig(collision_margin=0.06), near[None])
    assert wide.check(Q, qn).reason == COLLISION
    f.set_cloud(np.zeros((0, 3)))
    assert f.check(Q, qn).approved


def test_collision_between_the_waypoints_is_refused(model):
    """An obstacle at the middle of the step, clear of both ends, is caught by the path checks."""
    qn = Q.copy()
    qn[0] += 1.2
    mid = Q.copy()
    mid[0] += 0.6
    T = tcp(model, mid)
    p = T[:3, 3] - 0.06 * T[:3, 2]  # inside the hand at the middle of the step
    f = SafetyFilter(model, 4.0, cloud=p[None])  # a long period: a big step is slow enough
    c = f.clearances(np.stack([Q, mid, qn]))[0]
    assert c[0] > 0.05 and c[1] < 0 and c[2] > 0.05
    d_end = SafetyFilter(model, 4.0, config=SafetyConfig(path_checks=1), cloud=p[None]).check(Q, qn)
    assert d_end.approved  # only q_next checked: misses it
    d = SafetyFilter(model, 4.0, config=SafetyConfig(path_checks=2), cloud=p[None]).check(Q, qn)
    assert_held(d, Q, COLLISION)
    assert "waypoint 1/2" in d.detail


def test_self_collision_is_refused(model):
    f = SafetyFilter(model, DT, config=SafetyConfig(allow_escape=False))
    q = SELF_COLLIDING.copy()
    qn = q.copy()
    qn[1] += 0.01
    d = f.check(q, qn)
    assert_held(d, q, SELF_COLLISION)
    assert d.self_clearance < 0
    assert SafetyFilter(model, DT, config=SafetyConfig(check_self=False)).check(q, qn).approved


def test_escaping_from_a_violation_is_allowed_only_when_it_moves_away(model):
    T = tcp(model, Q)
    inside = T[:3, 3] - 0.06 * T[:3, 2]  # a point inside the hand's spheres
    f = SafetyFilter(model, DT, cloud=inside[None])
    up = Q.copy()
    up[1] -= 0.06  # lifts the hand away from the point
    down = Q.copy()
    down[1] += 0.06
    c0 = f.clearances(Q[None])[0][0]
    assert c0 < 0
    d = f.check(Q, up)
    assert d.approved and d.clearance > c0
    assert f.check(Q, down).reason == COLLISION
    assert f.check(Q, Q).reason == COLLISION  # standing still does not get it out
    strict = SafetyFilter(model, DT, config=SafetyConfig(allow_escape=False), cloud=inside[None])
    assert strict.check(Q, up).reason == COLLISION


def test_bad_input_names_the_field(model):
    f = SafetyFilter(model, DT)
    q = Q.copy()
    q[2] = np.nan
    with pytest.raises(InputError) as e:
        f.check(q, Q)
    assert e.value.field == "q[2]"
    with pytest.raises(InputError) as e:
        f.check(Q, Q[:6])
    assert e.value.field == "q_next"
    with pytest.raises(InputError) as e:
        f.set_cloud(np.full((2, 3), np.nan))
    assert e.value.field == "cloud[0]"
    for kw, field in [({"velocity_scale": 0.0}, "safety.velocity_scale"), ({"path_checks": 0}, "safety.path_checks"),
                      ({"collision_margin": float("nan")}, "safety.collision_margin")]:  # fmt: skip
        with pytest.raises(InputError) as e:
            SafetyConfig(**kw)
        assert e.value.field == field
    with pytest.raises(InputError) as e:
        SafetyFilter(model, 0.0)
    assert e.value.field == "dt"
