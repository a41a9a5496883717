"""The closed loop end to end: a fresh tiny checkpoint on a small problem (consistent result fields,
rates, latencies), a scripted policy that reaches its target, moving obstacles (rendered where they
are, judged where they are), the safety filter engaging on bad commands, and bad input."""

from __future__ import annotations

import json
import logging
from dataclasses import replace

import numpy as np
import pytest
import torch

from elmp.deploy import (
    CameraConfig,
    CircularMotion,
    LinearMotion,
    MovingObstacle,
    SimWorld,
    crossing_sphere,
    default_cameras,
    load_policy,
    perceive,
    run_closed_loop,
    scene_at,
    scene_cloud,
    voxel_downsample,
)
from elmp.deploy.self_filter import SelfFilter
from elmp.errors import InputError
from elmp.geometry.primitives import Box, Sphere
from elmp.geometry.transforms import matrix_to_quat_np
from elmp.policy.checkpoint import fresh_checkpoint
from elmp.policy.networks import Policy
from elmp.policy.presets import get_preset
from elmp.tools.tool import Tool
from elmp.types import Problem

TINY_OBS = get_preset("tiny").observation
TINY_NET = get_preset("tiny").network("elmp")
Q0 = np.array([-0.4, -0.3, 0.0, -2.4, 0.0, 2.1, 0.8])
Q_GOAL = Q0 + np.array([0.3, 0.15, 0.0, 0.2, 0.0, 0.05, 0.0])
ROD = Tool("rod", (Box((0.0, 0.0, 0.08), (1.0, 0, 0, 0), (0.01, 0.01, 0.08)),))
CAMS = default_cameras(width=64, height=48, noise_std=0.002, dropout=0.02)


def tcp(model, q):
    return model.tcp(model.frames(torch.as_tensor(np.atleast_2d(q), dtype=model.dtype)))[0].double().numpy()


@pytest.fixture(scope="module")
def policy():
    torch.set_num_threads(1)
    return load_policy(fresh_checkpoint(TINY_NET, TINY_OBS, seed=1))


@pytest.fixture(scope="module")
def world():
    w = SimWorld()
    yield w
    w.close()


@pytest.fixture(scope="module")
def problem(policy):
    return make_problem(policy.builder.model)


def make_problem(model) -> Problem:
    """A table and a block beside the hand; the target is the TCP pose of Q_GOAL (the straight joint
    path there is collision-free)."""
    T0, T = tcp(model, Q0), tcp(model, Q_GOAL)
    block = [float(T0[0, 3]), float(T0[1, 3]) - 0.22, float(T0[2, 3])]
    return Problem.from_dict({
        "id": "deploy-0", "env": "tabletop", "tool": ROD.to_dict(), "start": Q0.tolist(), "hard": False,
        "scene": {"obstacles": [
            {"type": "box", "name": "table", "center": [0.75, 0.0, 0.0], "quaternion": [1, 0, 0, 0],
             "half_extents": [0.35, 0.6, 0.02]},
            {"type": "box", "name": "block", "center": block, "quaternion": [1, 0, 0, 0],
             "half_extents": [0.04, 0.03, 0.06]}]},
        "target": {"position": T[:3, 3].tolist(), "quaternion": matrix_to_quat_np(T[:3, :3]).tolist()},
    })  # fmt: skip


class GoalNet(torch.nn.Module):
    """A scripted 'network': steps towards a goal configuration, at most ``step`` rad per joint, reading
    q back from the observation's normalised joints; ``bad`` maps call index -> a replacement Δq."""

    def __init__(self, model, goal, step=0.05, bad=None):
        super().__init__()
        self.lo, self.span = model.lower.to(model.dtype), (model.upper - model.lower).to(model.dtype)
        self.goal = torch.as_tensor(goal, dtype=model.dtype)
        self.step, self.bad, self.calls = step, dict(bad or {}), 0

    def forward(self, obs):
        q = self.lo + (obs["q_norm"] + 1) / 2 * self.span
        out = torch.clamp(self.goal - q, -self.step, self.step)
        if self.calls in self.bad:
            out = torch.as_tensor(self.bad[self.calls], dtype=out.dtype).expand_as(out)
        self.calls += 1
        return out


def test_runs_end_to_end_with_a_fresh_checkpoint(policy, problem, world):
    r = run_closed_loop(policy, problem, CAMS, max_steps=9, seed=3, world=world)
    K = 3
    assert r.problem_id == "deploy-0" and not r.reached and not r.success  # random increments, 9 steps
    assert r.n_steps == 9 and r.configurations.shape == (10, 7) and r.executed.shape == (9 * K + 1, 7)
    np.testing.assert_allclose(r.times, np.arange(9 * K + 1) / 90.0)
    np.testing.assert_array_equal(r.executed[::K], r.configurations)  # every K-th waypoint is a step's command
    np.testing.assert_array_equal(r.configurations[0], Q0)
    # perception at 10 Hz: t = 0, 0.1, 0.2 s of the 0.3 s run; a static snapshot in between
    np.testing.assert_allclose(r.frame_times, [0.0, 0.1, 0.2], atol=1e-9)
    assert r.cloud_sizes.shape == (3, 3) and np.all(r.cloud_sizes[:, 0] >= r.cloud_sizes[:, 1])
    assert np.all(r.cloud_sizes[:, 1] >= r.cloud_sizes[:, 2]) and np.all(r.cloud_sizes[:, 2] > 100)
    assert np.all(r.robot_points[:, 0] > 50) and np.all(r.robot_points[:, 1] <= 0.01 * r.robot_points[:, 0])
    for k in ("render", "self_filter", "resample", "perception"):
        assert len(r.latency[k]) == 3 and np.all(r.latency[k] > 0)
    for k in ("observation", "policy", "safety", "step"):
        assert len(r.latency[k]) == 9 and np.all(r.latency[k] > 0)
    np.testing.assert_allclose(r.latency["step"], r.latency["observation"] + r.latency["policy"] + r.latency["safety"])
    summary = r.latency_summary()
    assert summary["policy"]["n"] == 9 and summary["policy"]["p95_ms"] >= summary["policy"]["mean_ms"] * 0.5
    assert r.n_holds == sum(r.hold_reasons.values()) == len(r.events) and 0 <= r.hold_rate <= 1
    assert r.env_hits.shape == r.self_hits.shape == (9 * K + 1,)
    assert r.collision == bool(r.env_hits.any() or r.self_hits.any())
    assert r.success == (r.reached and not r.collision)
    model = policy.builder.model
    T, Tt = tcp(model, r.configurations[-1]), problem.target.matrix
    assert r.position_error == pytest.approx(np.linalg.norm(T[:3, 3] - Tt[:3, 3]), abs=1e-5)
    assert r.sim_time_s == pytest.approx(0.3)
    json.dumps(r.to_dict())
    # deterministic given the seed
    again = run_closed_loop(policy, problem, CAMS, max_steps=9, seed=3, world=world)
    np.testing.assert_array_equal(again.configurations, r.configurations)


def test_a_scripted_policy_reaches_the_target(policy, problem, world):
    goal = Policy(GoalNet(policy.builder.model, Q_GOAL), policy.builder)
    r = run_closed_loop(goal, problem, CAMS, max_steps=40, world=world)
    assert r.reached and r.success and not r.collision and r.n_holds == 0
    assert r.position_error < 0.01 and r.rotation_error_deg < 15
    assert r.n_steps < 40 and len(r.latency["policy"]) == r.n_steps


def test_the_safety_filter_engages_on_bad_commands(policy, problem, world, caplog):
    model = policy.builder.model
    nan_at_2 = Policy(GoalNet(model, Q_GOAL, bad={2: float("nan")}), policy.builder)
    with caplog.at_level(logging.INFO, logger="elmp.deploy"):
        r = run_closed_loop(nan_at_2, problem, CAMS, max_steps=5, world=world)
    assert r.hold_reasons == {"non_finite": 1} and r.n_holds == 1
    assert [(e.step, e.reason) for e in r.events] == [(2, "non_finite")]
    np.testing.assert_array_equal(r.configurations[3], r.configurations[2])  # held
    assert not np.array_equal(r.configurations[2], r.configurations[1])  # moving otherwise
    assert np.all(np.isfinite(r.executed))
    assert any("non_finite" in m for m in caplog.messages)

    fast = Policy(GoalNet(model, Q_GOAL, step=0.3), policy.builder)  # 9 rad/s
    r = run_closed_loop(fast, problem, CAMS, max_steps=4, world=world, rate_limit=False)
    assert r.hold_reasons == {"velocity": 4} and not r.reached
    assert np.all(r.configurations == Q0) and "rad/s" in r.events[0].detail


def test_the_rate_limit_scales_fast_steps_to_the_velocity_limits(policy, problem, world):
    """The same 9 rad/s policy with the rate limit (the default): no holds, each step as fast as the
    datasheet limits allow along the commanded direction."""
    from elmp.deploy.safety import SafetyFilter

    model = policy.builder.model
    fast = Policy(GoalNet(model, Q_GOAL, step=0.3), policy.builder)
    r = run_closed_loop(fast, problem, CAMS, max_steps=4, world=world)
    assert r.n_holds == 0
    steps = np.abs(np.diff(r.configurations, axis=0))
    limit = SafetyFilter(model, 1 / 30.0).max_step
    assert (steps <= limit + 1e-9).all()
    assert np.allclose((steps / limit).max(1), 1.0)  # the fastest joint at its limit
    D = np.clip(Q_GOAL - Q0, -0.3, 0.3)  # what the network commanded first
    d1 = r.configurations[1] - Q0
    np.testing.assert_allclose(d1 / np.linalg.norm(d1), D / np.linalg.norm(D), atol=1e-5)  # the same direction


def test_a_moving_obstacle_is_seen_where_it_is(policy, problem, world):
    ball = MovingObstacle(Sphere((0.0, 0.0, 0.0), (1, 0, 0, 0), 0.06),
                          LinearMotion((0.7, 0.3, 0.4), (0.7, -0.3, 0.4), speed=0.6, bounce=False))  # fmt: skip
    world.set_problem(problem.scene, problem.tool, [ball])
    sf = SelfFilter(policy.builder.model, problem.tool)
    seen = []
    for t in (0.0, 0.5):
        world.set_state(Q0, t)
        per = perceive(world, default_cameras(), Q0, 64, sf, np.random.default_rng(0), voxel=0.0)
        c = ball.position(t)
        on = np.abs(np.linalg.norm(per.cloud - c, axis=1) - 0.06) < 0.01
        seen.append(on.sum())
        other = ball.position(0.5 - t)
        assert not (np.abs(np.linalg.norm(per.cloud - other, axis=1) - 0.06) < 0.005).any()
    assert min(seen) > 20
    np.testing.assert_allclose(ball.position(0.5), [0.7, 0.0, 0.4])
    np.testing.assert_allclose(ball.position(2.0), [0.7, -0.3, 0.4])  # stopped at the end

    r = run_closed_loop(policy, problem, CAMS, [ball], max_steps=6, world=world)
    np.testing.assert_allclose(r.obstacle_positions[:, 0], ball.positions(r.frame_times))
    assert r.obstacle_positions.shape == (2, 1, 3) and r.obstacle_positions[1, 0, 1] < r.obstacle_positions[0, 0, 1]


def test_an_obstacle_sweeping_into_the_arm_is_a_ground_truth_collision(policy, problem, world):
    """A still robot (Δq = 0) and a ball sweeping into the hand: the ground truth judges every
    waypoint against the scene at the waypoint's time."""
    model = policy.builder.model
    T = tcp(model, Q0)
    hand = T[:3, 3] - 0.06 * T[:3, 2]
    ball = MovingObstacle(Sphere((0.0, 0.0, 0.0), (1, 0, 0, 0), 0.05),
                          LinearMotion(hand + [0.0, 0.5, 0.0], hand, speed=1.0, bounce=False))  # fmt: skip
    still = Policy(GoalNet(model, Q0), policy.builder)
    r = run_closed_loop(still, problem, CAMS, [ball], max_steps=18, world=world)
    assert r.env_collision and not r.env_hits[0] and r.env_hits[-1] and not r.success
    assert 0.2 < r.first_collision_time < 0.5  # the ball touches the hand ~0.35-0.45 s in
    first = int(np.argmax(r.env_hits))
    assert not r.env_hits[:first].any() and r.env_hits[first:].all()
    np.testing.assert_allclose(r.configurations, np.broadcast_to(Q0, r.configurations.shape), atol=1e-6)
    # without the ball the same run is collision-free
    assert not run_closed_loop(still, problem, CAMS, max_steps=3, world=world).collision


def test_the_safety_filter_stops_the_arm_before_a_seen_obstacle(policy, problem, world):
    """A ball on the hand's route (22 cm from the arm at the start): the cloud shows it, the commands
    that would run the arm's spheres into its points are refused, and the arm stops short of it."""
    model = policy.builder.model
    D = Q_GOAL - Q0
    Tb = tcp(model, Q0 + 2.0 * D)
    at = Tb[:3, 3] - 0.06 * Tb[:3, 2]  # where the hand will be two thirds of the way
    ball = MovingObstacle(Sphere((0.0, 0.0, 0.0), (1, 0, 0, 0), 0.04),
                          LinearMotion(at, at + [0.0, 0.0, 0.05], speed=0.02))  # fmt: skip
    onward = Policy(GoalNet(model, Q0 + 2.5 * D, step=0.05), policy.builder)
    r = run_closed_loop(onward, problem, default_cameras(), [ball], max_steps=18, world=world)
    assert r.hold_reasons.get("collision", 0) >= 3, r.hold_reasons
    assert {e.reason for e in r.events} == {"collision"} and "cloud clearance" in r.events[0].detail
    progress = (r.configurations[-1] - Q0) @ D / (D @ D)
    assert 0.5 < progress < 2.0, progress  # it went some way, and stopped short of the ball
    # (the arm itself occludes the side of the ball it approaches, so the hold comes late: the ground
    # truth may still see the hand touch the ball — that is what the benchmark's collision rate counts)
    free = run_closed_loop(onward, problem, default_cameras(), max_steps=18, world=world)
    assert free.n_holds == 0 and (free.configurations[-1] - Q0) @ D / (D @ D) > 2.2


def test_the_clearance_projection_steers_the_arm_off_a_seen_obstacle(policy, problem, world):
    """The same ball on the route: with the clearance projection the commands are bent away from its
    points before the safety filter sees them, so it has fewer commands to refuse; without a ball
    the projection changes nothing on this free route."""
    from elmp.policy.clearance import ClearanceConfig

    model = policy.builder.model
    D = Q_GOAL - Q0
    Tb = tcp(model, Q0 + 2.0 * D)
    at = Tb[:3, 3] - 0.06 * Tb[:3, 2]
    ball = MovingObstacle(Sphere((0.0, 0.0, 0.0), (1, 0, 0, 0), 0.04),
                          LinearMotion(at, at + [0.0, 0.0, 0.05], speed=0.02))  # fmt: skip
    onward = Policy(GoalNet(model, Q0 + 2.5 * D, step=0.05), policy.builder)
    cfg = ClearanceConfig(margin=0.05, iterations=5, step=2.0)
    plain = run_closed_loop(onward, problem, default_cameras(), [ball], max_steps=18, world=world)
    steered = run_closed_loop(onward, problem, default_cameras(), [ball], max_steps=18, world=world, clearance=cfg)
    assert steered.hold_reasons.get("collision", 0) < plain.hold_reasons.get("collision", 0), (
        steered.hold_reasons,
        plain.hold_reasons,
    )
    free = run_closed_loop(onward, problem, default_cameras(), max_steps=6, world=world)
    free_c = run_closed_loop(onward, problem, default_cameras(), max_steps=6, world=world, clearance=cfg)
    np.testing.assert_allclose(free_c.configurations, free.configurations, atol=1e-6)


def test_scripted_motions():
    lin = LinearMotion((0.0, 0.0, 0.5), (0.4, 0.0, 0.5), speed=0.2)  # 2 s per leg
    np.testing.assert_allclose(lin.positions([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])[:, 0], [0.0, 0.2, 0.4, 0.2, 0.0, 0.2])
    t = np.linspace(0, 8, 801)
    speed = np.linalg.norm(np.diff(lin.positions(t), axis=0), axis=1) / np.diff(t)
    assert np.mean(np.isclose(speed, 0.2)) > 0.98  # all but the turning points
    once = LinearMotion((0.0, 0.0, 0.5), (0.4, 0.0, 0.5), speed=0.2, bounce=False)
    np.testing.assert_allclose(once.positions([1.0, 2.0, 9.0])[:, 0], [0.2, 0.4, 0.4])
    circ = CircularMotion((0.5, 0.0, 0.4), radius=0.2, speed=0.1, axis=(0.0, 0.0, 1.0), phase=0.0)
    p = circ.positions(t)
    np.testing.assert_allclose(np.linalg.norm(p - [0.5, 0.0, 0.4], axis=1), 0.2)
    np.testing.assert_allclose(p[:, 2], 0.4)
    np.testing.assert_allclose(np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t), 0.1, rtol=1e-4)
    tilted = CircularMotion((0.0, 0.0, 0.0), radius=0.1, speed=0.3, axis=(1.0, 0.0, 0.0))
    assert np.allclose(tilted.positions(t)[:, 0], 0.0)  # in the plane normal to the axis
    a, b = np.array([0.4, -0.2, 0.3]), np.array([0.4, 0.2, 0.3])
    ball = crossing_sphere(a, b, radius=0.05, speed=0.25, amplitude=0.3, rng=np.random.default_rng(0))
    path = ball.positions(np.linspace(0, 2.4, 241))
    assert np.linalg.norm(path - (a + b) / 2, axis=1).min() < 1e-3  # crosses the route's midpoint
    assert np.allclose(path[:, 1], 0.0) and np.ptp(path[:, 0]) == pytest.approx(0.6)
    from elmp.types import Scene

    sc = scene_at(Scene((Box((1.0, 0.0, 0.0), (1, 0, 0, 0), (0.1, 0.1, 0.1)),)), [ball], 1.2)
    assert len(sc.obstacles) == 2 and sc.obstacles[1].radius == 0.05
    np.testing.assert_allclose(sc.obstacles[1].center, ball.position(1.2))
    for kw, field in [({"speed": -1.0}, "motion.speed"), ({"start": (0.0, 0.0)}, "motion.start")]:
        with pytest.raises(InputError) as e:
            LinearMotion(**{"start": (0.0, 0.0, 0.0), "end": (1.0, 0.0, 0.0), "speed": 0.1, **kw})
        assert e.value.field == field


def test_scene_cloud_resampling():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (5000, 3))
    out = scene_cloud(pts, 1024, np.random.default_rng(1))
    assert out.shape == (1024, 3) and out.dtype == np.float32
    assert len(np.unique(out, axis=0)) == 1024
    few = scene_cloud(pts[:100], 256, np.random.default_rng(1))
    assert few.shape == (256, 3) and len(np.unique(few, axis=0)) == 100  # every point, then repeats
    np.testing.assert_array_equal(scene_cloud(pts, 512, np.random.default_rng(2)),
                                  scene_cloud(pts, 512, np.random.default_rng(2)))  # fmt: skip
    # a farthest-point prefix: its spread beats a random subset's
    from scipy.spatial import cKDTree

    gap = cKDTree(out[:64]).query(pts)[0].max()
    rand = cKDTree(pts[rng.choice(5000, 64, replace=False)]).query(pts)[0].max()
    assert gap < rand
    with pytest.raises(InputError) as e:
        scene_cloud(np.zeros((0, 3)), 64, rng)
    assert e.value.field == "cloud"
    v = voxel_downsample(pts, 0.5)
    assert len(v) <= 64 and len(np.unique(np.floor(v / 0.5), axis=0)) == len(v)


def test_bad_input_names_the_field(policy, problem, world):
    q = Q0.copy()
    q[3] = -0.01  # j4's upper limit is -0.0698
    with pytest.raises(InputError) as e:
        run_closed_loop(policy, replace(problem, start=tuple(q)), CAMS, max_steps=2, world=world)
    assert e.value.field == "problem.start[3]"
    q[3] = np.nan
    with pytest.raises(InputError) as e:
        run_closed_loop(policy, replace(problem, start=tuple(q)), CAMS, max_steps=2, world=world)
    assert e.value.field == "problem.start[3]"
    with pytest.raises(InputError) as e:
        run_closed_loop(policy, problem, CAMS, policy_hz=0, world=world)
    assert e.value.field == "policy_hz"
    with pytest.raises(InputError) as e:
        run_closed_loop(policy, problem, ["not a camera"], world=world)
    assert e.value.field == "camera_cfg"
    sky = CameraConfig(width=16, height=12, eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 5.0), up=(1.0, 0.0, 0.0))
    with pytest.raises(InputError) as e:
        run_closed_loop(policy, problem, sky, max_steps=2, world=world)
    assert e.value.field == "cloud"
    with pytest.raises(InputError) as e:
        run_closed_loop(42, problem, CAMS, world=world)
    assert e.value.field == "checkpoint"


def test_cli_deploy_prints_the_summary_and_writes_json(problem, tmp_path, capsys):
    from elmp.cli import main
    from elmp.policy.checkpoint import save_checkpoint
    from elmp.problems.io import save_problems

    ck, pf, out = str(tmp_path / "tiny.pt"), str(tmp_path / "p.json"), str(tmp_path / "deploy.json")
    save_checkpoint(ck, fresh_checkpoint(TINY_NET, TINY_OBS, seed=1))
    save_problems([problem], pf)
    assert main(["deploy", "--checkpoint", ck, "--problems", pf, "--moving", "--max-steps", "3", "--quiet",
                 "--json", out]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "moving" in text and "holds/step" in text and "bare step" in text and "x bare step" in text
    doc = json.loads(open(out).read())
    assert doc["format"] == "elmp.deploy/1" and doc["moving"] and doc["summary"]["n"] == 1
    assert doc["clearance"] is not None and doc["clearance"]["iterations"] > 0  # on by default
    assert doc["runs"][0]["problem_id"] == "deploy-0" and doc["runs"][0]["n_steps"] == 3
    assert doc["summary"]["latency"]["policy"]["n"] == 3
    assert main(["deploy", "--checkpoint", str(tmp_path / "none.pt"), "--problems", pf]) == 2
    assert "--checkpoint" in capsys.readouterr().err
    assert main(["deploy", "--checkpoint", ck, "--problems", pf, "--max-steps", "0"]) == 2
    assert "--max-steps" in capsys.readouterr().err
