"""The reactive MPC baseline: reaches an easy target, respects its step limit, stops at the cap, bad input."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.geometry.primitives import Box, Sphere
from elmp.geometry.sdf import pack_scenes
from elmp.planning.classical import baseline_plan
from elmp.planning.mpc import MPCConfig, plan, step_cost
from elmp.planning.optimizer import Objective
from elmp.robot.ik import tcp_pose_errors
from elmp.robot.model import pack_tool_spheres, robot_model
from elmp.runtime import torch_threads
from elmp.tools import make_tool
from elmp.types import Pose, Problem, Scene

ID = (1.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def easy():
    """start = neutral, target = FK of a configuration ≈ 0.8 rad away, a box far behind the robot."""
    model = robot_model(torch.float64)
    r = model.robot
    qg = r.neutral + np.array([0.6, 0.2, 0.0, 0.3, 0.0, -0.2, 0.2])
    with torch.no_grad():
        T = model.tcp(model.frames(torch.as_tensor(qg[None])))[0].numpy()
    far = Box(center=(-0.45, -0.45, 0.15), quaternion=ID, half_extents=(0.05, 0.05, 0.05))
    return Problem("easy", "custom", Scene((far,)), make_tool("screwdriver-1"), tuple(r.neutral), Pose.from_matrix(T))


def test_registry():
    assert baseline_plan("mpc") is plan


def test_reaches_easy_target(easy):
    cfg = MPCConfig()
    tr = plan(easy, cfg)
    x = tr.extras
    assert x["success"] and x["reason"] == "ok" and x["reached"] and x["collision_free"], x
    q = tr.configurations
    assert q.shape == (x["steps"] + 1, 7) and 1 <= x["steps"] < cfg.max_steps
    np.testing.assert_allclose(q[0], easy.start)
    model = robot_model(torch.float64)
    pos, rot = tcp_pose_errors(model, q[-1:], easy.target.matrix)
    assert pos[0] < 0.01 and rot[0] < 15.0
    # the step before the last was not yet within the tolerances: the rollout stopped on arrival
    pos2, rot2 = tcp_pose_errors(model, q[-2:-1], easy.target.matrix)
    assert pos2[0] >= 0.01 or rot2[0] >= 15.0
    # every increment within ±max_step, every waypoint inside the limits and free under the sphere model
    assert np.abs(np.diff(q, axis=0)).max() <= cfg.max_step + 1e-6  # float32 state
    assert np.all(q >= model.robot.lower - 1e-9) and np.all(q <= model.robot.upper + 1e-9)
    n = len(q)
    free = model.collision_free(
        torch.as_tensor(q),
        pack_scenes([easy.scene], torch.float64).index(torch.zeros(n, dtype=torch.long)),
        pack_tool_spheres([easy.tool], torch.float64).expand(n, -1, -1),
    )
    assert bool(free.all())
    assert tr.planner == "mpc"
    json.dumps(tr.to_dict())  # extras are plain JSON values
    assert 0 < tr.first_action_time_s < tr.planning_time_s


def test_stops_at_step_cap_when_unreachable(easy):
    cfg = MPCConfig(max_steps=12)
    tr = plan(replace(easy, target=Pose((2.0, 0.0, 0.5))), cfg)
    assert tr.configurations.shape == (13, 7)
    assert tr.extras["success"] is False and tr.extras["reason"] == "step_cap" and not tr.extras["reached"]
    assert tr.extras["steps"] == 12
    assert tr.extras["position_error"] > 1.0


def test_start_in_collision_reports_failure(easy):
    wall = Sphere(center=(0.0, 0.0, 0.55), quaternion=ID, radius=0.15)  # around links 2-4 at neutral
    tr = plan(replace(easy, scene=Scene((wall,))), MPCConfig())
    assert tr.extras["success"] is False and tr.extras["reason"] == "start_invalid"
    assert tr.configurations.shape == (1, 7)


def test_bad_input_raises(easy):
    with pytest.raises(InputError, match="start"):
        plan(replace(easy, start=(math.nan,) + tuple(easy.start[1:])))
    with pytest.raises(InputError, match="quaternion"):
        plan(replace(easy, target=Pose((0.4, 0.0, 0.3), (2.0, 0.0, 0.0, 0.0))))


def test_step_cost_gradient_matches_finite_differences(easy):
    cfg = MPCConfig(dtype=torch.float64, margin=0.1, self_margin=0.05, max_step=0.05)
    near = Sphere(center=(0.42, 0.0, 0.45), quaternion=ID, radius=0.05)  # a few cm from the hand at neutral
    obj = Objective(replace(easy, scene=Scene((near,))), cfg)
    rng = np.random.default_rng(1)
    q = torch.as_tensor(easy.start)
    delta = torch.as_tensor(rng.normal(0.0, 0.05, (cfg.horizon, 7))).requires_grad_(True)  # some beyond max_step
    prev = torch.as_tensor(rng.normal(0.0, 0.02, 7))
    with torch_threads(1):
        c = step_cost(obj, q, delta, prev, cfg)
        (g,) = torch.autograd.grad(c, delta)
        fd = torch.zeros_like(delta)
        h = 1e-6
        with torch.no_grad():
            for idx in np.ndindex(*delta.shape):
                e = torch.zeros_like(delta)
                e[idx] = h
                fd[idx] = (step_cost(obj, q, delta + e, prev, cfg) - step_cost(obj, q, delta - e, prev, cfg)) / (2 * h)
    assert float(obj.state_costs(q[None])["env"].detach()) > 0  # the collision hinge is active
    assert float(obj.state_costs(q[None])["self"].detach()) > 0  # and the (wide) self hinge
    torch.testing.assert_close(g, fd, atol=1e-5 * max(1.0, float(g.abs().max())), rtol=1e-4)
