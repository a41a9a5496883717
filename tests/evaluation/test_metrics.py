"""Per-run metrics (SPARC, goal errors, path lengths, success) and the aggregated metrics file."""

import json
import math

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.evaluation.metrics import METRIC_KEYS, RATE_KEYS, aggregate, paired_comparison, wilson
from elmp.geometry.primitives import Box
from elmp.geometry.transforms import axis_angle_to_matrix_np
from elmp.types import Pose, Problem, Scene, Trajectory
from elmp.verification.record import (
    TrajectoryRecord,
    ee_path_length,
    ee_speed_profile,
    evaluate_configurations,
    evaluate_trajectory,
    goal_errors,
    is_smooth,
    joint_path_length,
    joint_speed_profile,
    smoothness,
    sparc,
)

I4 = (1.0, 0.0, 0.0, 0.0)


def min_jerk_speed(duration: float, fs: float) -> np.ndarray:
    """Speed of a minimum-jerk point-to-point movement, sampled at fs over its duration."""
    t = np.arange(0.0, duration + 1e-12, 1.0 / fs)
    tau = t / duration
    return 30 * tau**2 - 60 * tau**3 + 30 * tau**4


def tcp(model, robot, q):
    return model.frames(torch.as_tensor(np.atleast_2d(q), dtype=torch.float64))[:, robot.frame_index(robot.tcp)].numpy()


def problem(robot, target: np.ndarray, obstacles=(), env="tabletop", pid="p-0"):
    return Problem(pid, env, Scene(tuple(obstacles)), None, tuple(robot.neutral), Pose.from_matrix(target))


def straight(q0, q1, n=20):
    s = np.linspace(0.0, 1.0, n) ** 2  # non-uniform steps along one segment
    return q0 + s[:, None] * (q1 - q0)


# --------------------------------------------------------------------------- SPARC
def test_minimum_jerk_speed_has_the_known_sparc():
    for fs in (12.5, 100.0):
        s = sparc(min_jerk_speed(4.0, fs), fs)
        assert -1.45 < s < -1.38  # ≈ −1.40: the smoothest usual profile
        assert s > -1.6


def test_noise_and_tremor_make_sparc_more_negative():
    fs = 12.5
    v = min_jerk_speed(4.0, fs)
    rng = np.random.default_rng(0)
    noisy = v + rng.normal(0.0, 0.2 * v.max(), len(v))
    t = np.arange(len(v)) / fs
    tremor = v * (1 + 0.3 * np.sin(2 * np.pi * 1.5 * t))
    assert sparc(noisy, fs) < -1.6
    assert sparc(tremor, fs) < -1.6
    assert sparc(noisy, fs) < sparc(tremor, fs) < sparc(v, fs)


def test_sparc_is_invariant_to_amplitude_and_duration():
    v = min_jerk_speed(2.0, 100.0)
    assert sparc(3.7 * v, 100.0) == pytest.approx(sparc(v, 100.0), abs=1e-12)
    # the same movement, slower, sampled at the same rate (so consistently resampled)
    assert sparc(min_jerk_speed(5.0, 100.0), 100.0) == pytest.approx(sparc(v, 100.0), abs=0.01)


def test_sparc_of_an_impulse_is_minus_one():
    # one sample: a flat spectrum (magnitude 1 on all 16 bins); the band 0..fc = 10 Hz at
    # fs = 16 Hz holds 11 bins, whose normalised frequency steps sum to exactly 1
    assert sparc(np.array([2.0]), 16.0) == pytest.approx(-1.0, abs=1e-12)
    assert sparc(np.zeros(10), 12.5) == 0.0  # no movement at all


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"speed": np.zeros((3, 2)), "fs": 1.0}, "speed"),
        ({"speed": np.zeros(0), "fs": 1.0}, "speed"),
        ({"speed": np.array([1.0, np.nan]), "fs": 1.0}, "speed[1]"),
        ({"speed": np.ones(4), "fs": 0.0}, "fs"),
        ({"speed": np.ones(4), "fs": 1.0, "amp_th": 1.5}, "amp_th"),
        ({"speed": np.ones(4), "fs": 1.0, "padlevel": -1}, "padlevel"),
        ({"speed": np.ones(4), "fs": 1.0, "fc": -2.0}, "fc"),
    ],
)
def test_sparc_rejects_bad_input(kwargs, field):
    with pytest.raises(InputError) as e:
        sparc(**kwargs)
    assert e.value.field == field


def test_smoothness_conventions():
    # SPEC §6 / MπNets: smooth iff both SPARC values < −1.6; SPARC's own sense: both > −1.6
    assert is_smooth(-2.0, -1.9) and not is_smooth(-1.4, -1.9)
    assert is_smooth(-1.4, -1.45, convention="sparc") and not is_smooth(-1.4, -2.0, convention="sparc")
    with pytest.raises(InputError) as e:
        is_smooth(-1.4, -1.4, convention="other")
    assert e.value.field == "convention"


def test_speed_profiles_of_a_constant_speed_joint_motion(robot, model):
    q = np.stack([robot.neutral + [0.01 * k, 0, 0, 0, 0, 0, 0] for k in range(6)])
    np.testing.assert_allclose(joint_speed_profile(q, 0.08), np.full(5, 0.125))
    p = tcp(model, robot, q)[:, :3, 3]
    np.testing.assert_allclose(ee_speed_profile(q, 0.08, robot), np.linalg.norm(np.diff(p, axis=0), axis=1) / 0.08)
    sj, se = smoothness(q, 0.08, robot)
    assert sj == pytest.approx(sparc(np.full(5, 0.125), 12.5)) and se < 0
    assert smoothness(q[:1], 0.08, robot) == (None, None)


# --------------------------------------------------------------------------- goal errors, lengths
def test_goal_errors_of_a_perturbed_target(robot, model, checker):
    q = robot.neutral + np.array([0.3, -0.2, 0.1, 0.2, 0.0, 0.1, -0.3])
    T = tcp(model, robot, q)[0]
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for d, ang, ok in ((0.005, 10.0, True), (0.02, 10.0, False), (0.005, 20.0, False)):
        G = T.copy()
        G[:3, 3] += d * np.array([0.6, 0.0, 0.8])
        G[:3, :3] = T[:3, :3] @ axis_angle_to_matrix_np(axis, math.radians(ang))[:3, :3]
        assert goal_errors(T, G) == pytest.approx((d, ang), abs=1e-9)
        rec = evaluate_configurations(problem(robot, G), straight(robot.neutral, q), checker=checker)
        assert rec.position_error_m == pytest.approx(d, abs=1e-9)
        assert rec.orientation_error_deg == pytest.approx(ang, abs=1e-6)
        assert not (rec.env_collision or rec.self_collision)
        assert rec.success is ok


def test_joint_path_length_of_a_straight_line(robot):
    q0, q1 = robot.neutral, robot.neutral + np.array([0.4, -0.3, 0.2, 0.5, -0.1, 0.3, 0.6])
    assert joint_path_length(straight(q0, q1)) == pytest.approx(np.linalg.norm(q1 - q0), rel=1e-12)
    assert joint_path_length(q0[None]) == 0.0


def test_ee_path_length_of_a_base_rotation_is_the_tcp_arc(robot, model):
    # joint 1 turns about the base z axis: the TCP runs on a circle of its horizontal radius r
    n, dtheta = 400, 1.2
    q = np.repeat(robot.neutral[None], n + 1, axis=0)
    q[:, 0] += np.linspace(-0.6, 0.6, n + 1)
    p = tcp(model, robot, robot.neutral)[0, :3, 3]
    r = math.hypot(p[0], p[1])
    chords = n * 2 * r * math.sin(dtheta / (2 * n))  # exactly what the waypoints trace
    assert ee_path_length(q, robot) == pytest.approx(chords, rel=1e-10)
    assert ee_path_length(q, robot) == pytest.approx(r * dtheta, rel=1e-5)


def test_collision_fails_a_run_that_reaches_its_goal(robot, model, checker):
    q = robot.neutral + np.array([0.6, 0, 0, 0, 0, 0, 0])
    p4 = tcp(model, robot, robot.neutral)[0, :3, 3]
    rec = evaluate_configurations(
        problem(robot, tcp(model, robot, q)[0], (Box(tuple(p4), I4, (0.04, 0.04, 0.04)),)),
        straight(robot.neutral, q),
        checker=checker,
    )
    assert rec.position_error_m < 1e-9 and rec.env_collision and not rec.success
    assert rec.collision["first_env_index"] == 0 and rec.collision["env_pairs"]


# --------------------------------------------------------------------------- records
def test_records_are_json_and_round_trip(robot, model, checker):
    q = robot.neutral + np.array([0.3, 0, 0, 0, 0, 0, 0])
    pr = problem(robot, tcp(model, robot, q)[0])
    traj = Trajectory(pr.id, straight(robot.neutral, q, 30), 0.08, "test", 0.25, 0.008)
    rec = evaluate_trajectory(pr, traj, checker)
    assert rec.success and rec.n_waypoints == 30 and rec.planner == "test"
    assert rec.solution_time_s == 0.25 and rec.cold_start_time_s == 0.008
    text = json.dumps(rec.to_dict(), allow_nan=False)
    assert TrajectoryRecord.from_dict(json.loads(text)) == rec
    with pytest.raises(InputError) as e:
        evaluate_trajectory(pr, Trajectory("other", traj.configurations))
    assert e.value.field == "trajectory.problem_id"
    none = evaluate_trajectory(pr, None, checker)
    assert not none.has_trajectory and not none.success and none.position_error_m is None
    json.dumps(none.to_dict(), allow_nan=False)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"dt": 0.0}, "dt"),
        ({"solution_time_s": -1.0}, "solution_time_s"),
        ({"cold_start_time_s": float("nan")}, "cold_start_time_s"),
        ({"smooth_convention": "x"}, "smooth_convention"),
    ],
)
def test_evaluate_rejects_bad_input(robot, checker, kwargs, field):
    pr = problem(robot, np.eye(4))
    with pytest.raises(InputError) as e:
        evaluate_configurations(pr, np.stack([robot.neutral] * 2), checker=checker, **kwargs)
    assert e.value.field == field
    with pytest.raises(InputError) as e:
        evaluate_configurations(pr, np.zeros((2, 5)), checker=checker)
    assert e.value.field == "configs"


# --------------------------------------------------------------------------- aggregation
def test_wilson_against_hand_computed_values():
    # z = 1.959964 (the exact 97.5 % normal quantile), z² = 3.841459. k=0, n=10: (0, z²/(n + z²)) =
    # (0, 3.841459/13.841459 = 0.277533); k=5, n=10: 0.5 ± z/(1 + z²/n)·sqrt(p(1-p)/n + z²/4n²)
    # = 0.5 ± 1.416072·0.186012 = 0.5 ± 0.263407
    assert wilson(0, 10) == pytest.approx((0.0, 0.277533), abs=1e-6)
    assert wilson(5, 10) == pytest.approx((0.236593, 0.763407), abs=1e-6)
    assert wilson(10, 10) == pytest.approx((0.722467, 1.0), abs=1e-6)
    assert wilson(0, 0) == (0.0, 1.0)
    for k, n in ((11, 10), (-1, 5), (1.5, 3)):
        with pytest.raises(InputError):
            wilson(k, n)


def _rec(env, success=False, **kw):
    base = dict(
        problem_id=f"{env}-x",
        env=env,
        has_trajectory=True,
        n_waypoints=10,
        position_error_m=0.005 if success else 0.03,
        orientation_error_deg=3.0 if success else 20.0,
        success=success,
        smooth=True,
        ee_path_length_m=1.0,
        joint_path_length_rad=2.0,
        solution_time_s=0.5,
        cold_start_time_s=0.01,
    )
    base.update(kw)
    return TrajectoryRecord(**base)


def test_aggregate_has_exactly_the_interface_keys():
    recs = [
        _rec("cubby", True, ee_path_length_m=1.0),
        _rec("cubby", True, ee_path_length_m=2.0),
        _rec("cubby", env_collision=True, tool_collision=True, ee_path_length_m=9.0),
        _rec("tabletop", self_collision=True, solution_time_s=None),
        TrajectoryRecord("tabletop-y", "tabletop", has_trajectory=False, solution_time_s=3.0),
    ]
    m = aggregate(recs)
    extras = {
        "by_env",
        "ci95",
        "tool_collision_rate",
        "n_with_trajectory",
        "n_success",
        "solution_time_median_s",
        "solution_time_p95_s",
    }
    assert set(m) - extras == set(METRIC_KEYS)
    assert set(m["by_env"]) == {"cubby", "tabletop"}
    for group in [m, *m["by_env"].values()]:
        assert set(group) - extras == set(METRIC_KEYS)
        for k in RATE_KEYS:
            assert group[k] is None or 0.0 <= group[k] <= 1.0
            assert set(group["ci95"]) >= set(RATE_KEYS)
    assert m["n"] == 5 and m["success_rate"] == pytest.approx(2 / 5)
    assert m["env_collision_rate"] == pytest.approx(1 / 4)  # over the 4 runs with a trajectory
    assert m["self_collision_rate"] == pytest.approx(1 / 4)
    assert m["position_within_1cm"] == pytest.approx(2 / 4) and m["position_within_5cm"] == 1.0
    assert m["orientation_within_15deg"] == pytest.approx(2 / 4)
    assert m["ee_path_length_m"] == pytest.approx(1.5)  # successful runs only
    assert m["solution_time_s"] == pytest.approx((0.5 * 3 + 3.0) / 4)
    assert m["tool_collision_rate"] == pytest.approx(1 / 4)
    lo, hi = m["ci95"]["success_rate"]
    assert lo < 0.4 < hi
    tab = m["by_env"]["tabletop"]
    assert tab["n"] == 2 and tab["success_rate"] == 0.0
    assert tab["ee_path_length_m"] is None and tab["joint_path_length_rad"] is None
    assert m["by_env"]["cubby"]["success_rate"] == pytest.approx(2 / 3)
    json.dumps(m, allow_nan=False)
    assert aggregate([r.to_dict() for r in recs]) == m
    assert "by_env" not in aggregate(recs, by_env=False)


def _paired(flags, key="env_collision", **kw):
    return [_rec("tabletop", problem_id=f"p{i}", **{key: f}, **kw) for i, f in enumerate(flags)]


def test_paired_comparison_exact_mcnemar():
    # 5 problems only B collides on, 0 only A, 3 both, 2 neither: p = 2 * 0.5^5 = 0.0625
    a = _paired([False] * 5 + [True] * 3 + [False] * 2)
    b = _paired([True] * 5 + [True] * 3 + [False] * 2)
    r = paired_comparison(a, b, "env_collision")
    assert (r["n"], r["only_a"], r["only_b"]) == (10, 0, 5)
    assert r["a"] == pytest.approx(0.3) and r["b"] == pytest.approx(0.8)
    assert r["p_value"] == pytest.approx(0.0625)
    # 3 vs 1 discordant: p = 2 * (C(4,0) + C(4,1)) / 2^4 = 0.625; symmetric in A and B
    a = _paired([True, True, True, False])
    b = _paired([False, False, False, True])
    assert paired_comparison(a, b, "env_collision")["p_value"] == pytest.approx(0.625)
    assert paired_comparison(b, a, "env_collision")["p_value"] == pytest.approx(0.625)
    # no discordant problem: p = 1
    assert paired_comparison(a, a, "env_collision")["p_value"] == 1.0


def test_paired_comparison_matches_problems_by_id_and_skips_missing_trajectories():
    a = _paired([True, True, False], key="success")
    b = list(reversed(_paired([True, False, False, True], key="success")))  # p3 only in B; order differs
    r = paired_comparison(a, b, "success")
    assert (r["n"], r["only_a"], r["only_b"]) == (3, 1, 0)
    # a run without a trajectory is a failed success but no evidence about collisions
    a = _paired([False, False], key="env_collision")
    b = _paired([True, True], key="env_collision")
    b[0] = _rec("tabletop", problem_id="p0", has_trajectory=False)
    assert paired_comparison(a, b, "env_collision")["n"] == 1
    assert paired_comparison(a, b, "success")["n"] == 2


def test_paired_comparison_bad_input():
    a = _paired([True])
    with pytest.raises(InputError, match="key"):
        paired_comparison(a, a, "reached")
    with pytest.raises(InputError, match="share no problem_id"):
        paired_comparison(a, [_rec("tabletop", problem_id="other")])
    with pytest.raises(InputError, match=r"a\[0\]"):
        paired_comparison([{"env": "tabletop"}], a)
