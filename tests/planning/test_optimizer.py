"""The trajectory-optimisation baseline: easy and blocked problems, exact sparse costs, gradients, bad input."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.geometry.sdf import pack_scenes
from elmp.planning.classical import baseline_plan
from elmp.planning.optimizer import EnvHinge, Objective, OptimizerConfig, ik_goals, initial_seeds, plan
from elmp.robot.ik import tcp_pose_errors
from elmp.robot.model import pack_tool_spheres, robot_model
from elmp.robot.sphere_checker import SphereChecker
from elmp.runtime import torch_threads
from elmp.tools import make_tool
from elmp.types import Pose, Problem, Scene

ID = (1.0, 0.0, 0.0, 0.0)


def _tcp(model, q) -> np.ndarray:
    q = torch.as_tensor(np.asarray(q, dtype=np.float64)[None]).to(model.dtype)
    with torch.no_grad():
        return model.tcp(model.frames(q))[0].double().numpy()


@pytest.fixture(scope="module")
def setup():
    """start = neutral, goal pose = FK of a configuration 1 rad away in j1; a screwdriver in hand;
    ``easy`` has one small box behind the robot, ``blocked`` adds a sphere at the TCP midway
    along the joint-space straight line."""
    model = robot_model(torch.float64)
    r = model.robot
    qs = r.neutral.copy()
    qg = r.neutral + np.array([1.0, 0.3, 0.0, 0.4, 0.0, -0.3, 0.3])
    tool = make_tool("screwdriver-1")
    far = Box(center=(-0.45, -0.45, 0.15), quaternion=ID, half_extents=(0.05, 0.05, 0.05))
    block = Sphere(center=tuple(_tcp(model, 0.5 * (qs + qg))[:3, 3]), quaternion=ID, radius=0.05)
    target = Pose.from_matrix(_tcp(model, qg))

    def problem(obstacles, pid):
        return Problem(pid, "custom", Scene(tuple(obstacles)), tool, tuple(qs), target)

    return {"model": model, "qs": qs, "easy": problem([far], "easy"), "blocked": problem([far, block], "blocked")}


def _assert_solved(tr, problem, model, cfg):
    q = tr.configurations
    assert tr.extras["success"], tr.extras
    assert tr.extras["reason"] == "ok"
    assert q.shape == (cfg.n_waypoints, 7)
    np.testing.assert_allclose(q[0], problem.start, atol=1e-6)
    pos, rot = tcp_pose_errors(model, q[-1:], problem.target.matrix)
    assert pos[0] < 0.01 and rot[0] < 15.0
    assert abs(tr.extras["position_error"] - pos[0]) < 1e-6
    free = model.collision_free(
        torch.as_tensor(q),
        pack_scenes([problem.scene], torch.float64, min_counts=(1, 1, 1)).index(torch.zeros(len(q), dtype=torch.long)),
        pack_tool_spheres([problem.tool], torch.float64).expand(len(q), -1, -1),
    )
    assert bool(free.all())
    assert np.all(q >= model.robot.lower - 1e-9) and np.all(q <= model.robot.upper + 1e-9)
    assert tr.planner == "optimizer"
    assert tr.planning_time_s > 0 and tr.first_action_time_s == tr.planning_time_s
    assert tr.dt > 0
    json.dumps(tr.to_dict())  # extras are plain JSON values


def test_registry():
    assert baseline_plan("optimizer") is plan and baseline_plan("mpc") is not plan


def test_easy_problem(setup):
    cfg = OptimizerConfig()
    p = setup["easy"]
    tr = plan(p, cfg, seed=0)
    _assert_solved(tr, p, setup["model"], cfg)


def test_avoids_obstacle_on_straight_line(setup):
    cfg = OptimizerConfig()
    p = setup["blocked"]
    model = setup["model"]
    checker = SphereChecker(p.scene, p.tool, env_margin=cfg.check_margin)
    goals, source = ik_goals(p, checker, cfg, np.random.default_rng(0), model)
    assert source == "analytic" and len(goals) >= 1
    seeds = initial_seeds(setup["qs"], goals, cfg, np.random.default_rng(0), model.robot.lower, model.robot.upper)
    assert seeds.shape == (cfg.n_seeds, cfg.n_waypoints, 7)
    # every straight-line initialisation collides ...
    assert not any(checker.path_valid(seeds[i]) for i in range(len(goals)))
    tr = plan(p, cfg, seed=0)
    # ... and the optimised trajectory is free (waypoints and edges)
    _assert_solved(tr, p, model, cfg)
    assert tr.extras["iterations"] > 0
    assert checker.path_valid(tr.configurations)
    # deterministic in the seed
    np.testing.assert_array_equal(plan(p, cfg, seed=0).configurations, tr.configurations)


def test_unreachable_target_reports_failure(setup):
    p = replace(setup["easy"], target=Pose((2.5, 0.0, 0.5)))
    tr = plan(p, OptimizerConfig(), seed=0)
    assert tr.extras["success"] is False
    assert tr.extras["reason"] == "no_ik_solution"
    assert tr.configurations.shape == (1, 7)
    assert tr.extras["position_error"] > 1.0


def test_start_in_collision_reports_failure(setup):
    p = setup["easy"]
    wall = Box(center=tuple(_tcp(setup["model"], setup["qs"])[:3, 3]), quaternion=ID, half_extents=(0.1, 0.1, 0.1))
    tr = plan(replace(p, scene=Scene((wall,))), OptimizerConfig())
    assert tr.extras["success"] is False and tr.extras["reason"] == "start_invalid"


@pytest.mark.parametrize("field", ["start", "target"])
def test_bad_input_raises(setup, field):
    p = setup["easy"]
    if field == "start":
        bad = replace(p, start=(math.nan,) + tuple(p.start[1:]))
    else:
        bad = replace(p, target=Pose((0.4, math.inf, 0.3)))
    with pytest.raises(InputError, match=field):
        plan(bad)
    with pytest.raises(InputError, match="start"):
        plan(replace(p, start=(5.0,) + tuple(p.start[1:])))  # outside the joint limits


def _scene():
    return Scene(
        (
            Box(center=(0.45, 0.0, 0.35), quaternion=(0.92, 0.2, 0.3, 0.1), half_extents=(0.08, 0.2, 0.05)),
            Cylinder(center=(0.3, 0.3, 0.3), quaternion=(0.8, 0.6, 0.0, 0.0), radius=0.06, height=0.3),
            Sphere(center=(0.4, -0.25, 0.5), quaternion=ID, radius=0.1),
        )
    )


def test_sparse_hinges_equal_dense_model_distances():
    """EnvHinge and Objective.self_hinge give RobotModel's dense hinges, values and gradients."""
    model = robot_model(torch.float64)
    scene, tool = _scene(), make_tool("hammer-2")
    cfg = OptimizerConfig(dtype=torch.float64)
    obj = Objective(Problem("x", "custom", scene, tool, tuple(model.robot.neutral), Pose((0.5, 0, 0.4))), cfg)
    rng = np.random.default_rng(3)
    q = torch.as_tensor(rng.uniform(model.robot.lower, model.robot.upper, (64, 7))).requires_grad_(True)
    ts = pack_tool_spheres([tool], torch.float64).expand(64, -1, -1)
    f = model.frames(q)
    dense_env = torch.relu(
        cfg.margin
        - model.env_distance(f, pack_scenes([scene], torch.float64).index(torch.zeros(64, dtype=torch.long)), ts)
    )
    dense_self = torch.relu(cfg.self_margin - model.self_distance(f, ts)).sum(1)
    g_env, g_self = (torch.autograd.grad(x.sum(), q, retain_graph=True)[0] for x in (dense_env, dense_self))
    assert float((dense_env > 0).float().mean()) > 0.01 and float((dense_self > 0).float().mean()) > 0.05
    c, r = model.all_spheres(model.frames(q), ts)
    env = EnvHinge(scene, cfg.margin, torch.float64)(c, r)
    slf = obj.self_hinge(c, r)
    torch.testing.assert_close(env, dense_env, atol=1e-12, rtol=0)
    torch.testing.assert_close(slf, dense_self, atol=1e-12, rtol=0)
    ge, gs = (torch.autograd.grad(x.sum(), q, retain_graph=True)[0] for x in (env, slf))
    torch.testing.assert_close(ge, g_env, atol=1e-10, rtol=0)
    torch.testing.assert_close(gs, g_self, atol=1e-10, rtol=0)


def test_cost_gradient_matches_finite_differences():
    """float64: autograd gradient of trajectory_cost vs central differences on a tiny case
    (2 seeds × 5 waypoints) where the collision, self, smoothness and target terms are all active."""
    model = robot_model(torch.float64)
    r = model.robot
    cfg = OptimizerConfig(dtype=torch.float64, n_waypoints=5, self_margin=0.05)
    q0 = r.neutral + np.array([0.0, 0.6, 0.0, 0.5, 0.0, 0.2, 0.0])
    p = Problem("g", "custom", _scene(), make_tool("wrench-1"), tuple(r.neutral), Pose((0.45, 0.1, 0.45)))
    obj = Objective(p, cfg)
    rng = np.random.default_rng(0)
    q = np.linspace(r.neutral, q0, 5)[None].repeat(2, 0) + rng.normal(0, 0.05, (2, 5, 7))
    q = torch.as_tensor(q).requires_grad_(True)
    with torch_threads(1):
        total, terms = obj.trajectory_cost(q)
        for k in ("env", "self", "vel", "acc", "pos", "rot"):
            assert float(terms[k].detach().min()) > 0, k
        (g,) = torch.autograd.grad(total.sum(), q)
        h = 1e-6
        fd = torch.zeros_like(q)
        with torch.no_grad():
            for idx in np.ndindex(*q.shape):
                e = torch.zeros_like(q)
                e[idx] = h
                fd[idx] = (obj.trajectory_cost(q + e)[0].sum() - obj.trajectory_cost(q - e)[0].sum()) / (2 * h)
    torch.testing.assert_close(g, fd, atol=1e-4 * max(1.0, float(g.abs().max())), rtol=1e-4)
