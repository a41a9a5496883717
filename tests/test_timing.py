"""Time parameterisation: within the datasheet limits (checked by finite differences), at rest at
both ends, through every waypoint; and `elmp export` to MoveIt YAML and CSV."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import yaml

from elmp.cli import main
from elmp.errors import InputError
from elmp.robot.description import panda
from elmp.timing import check_limits, export_text, time_parameterize, with_timing
from elmp.types import Trajectory

ROBOT = panda()


def paths():
    rng = np.random.default_rng(0)
    yield "straight", np.linspace(ROBOT.neutral, ROBOT.neutral + [0.8, 0.3, -0.2, 0.5, 0.4, -0.3, 1.0], 50)
    yield "random walk", ROBOT.neutral + np.cumsum(rng.normal(0, 0.05, (80, 7)), 0)
    yield "sharp corner", np.concatenate([np.linspace(ROBOT.neutral, ROBOT.neutral + [1, 0, 0, 0, 0, 0, 0], 20),
                                          np.linspace(ROBOT.neutral + [1, 0, 0, 0, 0, 0, 0],
                                                      ROBOT.neutral + [1, 0, 0, 0.6, 0, 0, 0], 20)[1:]])  # fmt: skip
    # a step-capped closed-loop policy's: steps shrinking towards the goal, then dithering around
    # it (TOPP-RA's jerk between such waypoints stays above the limit however low the accelerations)
    conv = ROBOT.neutral + np.outer(0.9 ** np.arange(100), [0.8, -0.5, 0.4, 0.9, -0.3, 0.6, 0.7])
    dither = conv[-1] + 2e-3 * np.outer((-1.0) ** np.arange(50), [1, -1, 1, 1, -1, 1, 1])
    yield "dithering", np.concatenate([conv, dither])
    yield "repeats", np.repeat(np.linspace(ROBOT.neutral, ROBOT.neutral + 0.3, 10), 3, axis=0)
    # a hybrid path into a stop (held-out cubby-9001-000026's): TOPP-RA's solution decelerated 1.4x
    # the limit between its last two waypoints before the finite-difference acceleration was checked
    yield "into a stop", _fixture("stop_path.npy")
    yield "slow end", _fixture("slow_end_path.npy")


def _fixture(name: str) -> np.ndarray:
    return np.load(os.path.join(os.path.dirname(__file__), "fixtures", name)).astype(float)


@pytest.mark.parametrize("name, q", list(paths()))
def test_within_the_datasheet_limits_and_at_rest(name, q):
    timed = time_parameterize(q, ROBOT)
    c = check_limits(timed, q, ROBOT)
    assert c["velocity"] <= 1.0 and c["acceleration"] <= 1.0 and c["jerk"] <= 1.0, (name, c)
    assert c["at_rest"] and c["monotonic"] and timed.time_from_start[0] == 0.0
    assert np.abs(timed.accelerations[[0, -1]]).max() == 0.0
    assert timed.duration > 0
    # the path itself is unchanged: times are per waypoint, repeats get the same time
    assert len(timed.time_from_start) == len(q)


def test_no_crawl_into_the_end(monkeypatch):
    """A hybrid path (held-out tabletop-9000-000074's) that TOPP-RA's forward pass timed at 47 s on
    an even grid (a near-zero path velocity at the last interior grid point, where the clamped
    spline's path velocity vanishes) and the limit test's paths: within 15 % of their time on a
    3,000-point grid."""
    from elmp import timing

    cases = [("slow end", _fixture("slow_end_path.npy")), *paths()]
    ours = [time_parameterize(q, ROBOT).duration for _, q in cases]
    monkeypatch.setattr(timing, "GRID_POINTS", 3000)
    for (name, q), d in zip(cases, ours):
        fine = time_parameterize(q, ROBOT).duration
        assert fine <= d <= 1.15 * fine, (name, d, fine)
    assert ours[0] < 3.0  # (47 s before)


def test_a_single_configuration_is_at_rest():
    timed = time_parameterize(ROBOT.neutral[None], ROBOT)
    assert timed.duration == 0.0 and not timed.velocities.any()


def test_export_moveit_and_csv(tmp_path):
    q = np.linspace(ROBOT.neutral, ROBOT.neutral + 0.4, 30)
    t = with_timing(Trajectory("p-0", q, planner="test", extras={"status": "ok", "success": True}))
    doc = yaml.safe_load(export_text(t, "moveit"))
    jt = doc["joint_trajectory"]
    assert jt["joint_names"] == list(ROBOT.joint_names) and len(jt["points"]) == 30
    times = [p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"] for p in jt["points"]]
    assert times[0] == 0 and all(b >= a for a, b in zip(times, times[1:]))
    assert np.allclose([p["positions"] for p in jt["points"]], q)
    assert all(len(p["velocities"]) == len(p["accelerations"]) == 7 for p in jt["points"])
    rows = export_text(t, "csv").strip().splitlines()
    assert rows[0].split(",")[:2] == ["time_from_start", "panda_joint1"] and len(rows) == 31
    assert len(rows[1].split(",")) == 1 + 21
    with pytest.raises(InputError) as e:
        export_text(Trajectory("p-1", q), "moveit")  # not timed
    assert e.value.field == "time_from_start"

    path = tmp_path / "t.json"
    path.write_text(json.dumps([t.to_dict(), t.to_dict()]))
    assert main(["export", str(path), "--format", "moveit", "--trust-file", "--out", str(tmp_path / "a.yaml")]) == 2
    assert main(["export", str(path), "--index", "1", "--format", "csv", "--out", str(tmp_path / "a.csv")]) == 2
    assert main(["export", str(path), "--index", "1", "--format", "csv", "--trust-file",
                 "--out", str(tmp_path / "a.csv")]) == 0  # fmt: skip
    assert (tmp_path / "a.csv").read_text().count("\n") == 31


def test_velocity_scale_slows_the_path_within_the_scaled_limits(robot):
    from elmp.errors import InputError
    from elmp.timing import check_limits, time_parameterize

    q = np.linspace(robot.neutral, robot.neutral + np.array([0.8, -0.4, 0.5, 0.6, -0.7, 0.3, 1.0]), 30)
    full = time_parameterize(q, robot)
    half = time_parameterize(q, robot, velocity_scale=0.5, acceleration_scale=0.5)
    # at half the velocity and half the acceleration and jerk limits: slower by 2 where velocity
    # limits the path, by sqrt(2) / cbrt(2) where acceleration / jerk do
    assert half.duration >= 1.5 * full.duration
    lim = check_limits(half, q, robot)
    assert lim["velocity"] <= 0.5 * 0.9 * 1.001 and lim["acceleration"] <= 0.5 * 0.9 * 1.001 and lim["at_rest"]
    for bad in (0.0, 1.5, float("nan"), "x"):
        with pytest.raises(InputError) as e:
            time_parameterize(q, robot, velocity_scale=bad)
        assert e.value.field == "velocity_scale"


def test_plan_and_export_take_the_scales(tmp_path, capsys):
    import json

    import elmp
    from elmp.cli import main

    [p] = elmp.sample_problems("tabletop", 1, seed=9000)
    p = type(p).from_dict({**p.to_dict(), "scene": {"obstacles": []}})
    elmp.save_problems([p], tmp_path / "p.json")
    assert main(["plan", "--problems", str(tmp_path / "p.json"), "--planner", "optimizer", "--out",
                 str(tmp_path / "t.json"), "--quiet"]) == 0  # fmt: skip
    assert main(["plan", "--problems", str(tmp_path / "p.json"), "--planner", "optimizer", "--velocity-scale", "0.5",
                 "--acceleration-scale", "0.5", "--out", str(tmp_path / "t5.json"), "--quiet"]) == 0  # fmt: skip
    full, half = (json.loads((tmp_path / n).read_text()) for n in ("t.json", "t5.json"))
    assert half["velocity_scale"] == 0.5 and half["time_from_start"][-1] >= 1.5 * full["time_from_start"][-1]
    out = tmp_path / "o.csv"
    assert main(["export", str(tmp_path / "t.json"), "--problems", str(tmp_path / "p.json"), "--format", "csv",
                 "--velocity-scale", "0.5", "--acceleration-scale", "0.5", "--out", str(out)]) == 0  # fmt: skip
    last = out.read_text().strip().splitlines()[-1].split(",")
    assert float(last[0]) >= 1.5 * full["time_from_start"][-1]
    capsys.readouterr()
    assert main(["plan", "--problems", str(tmp_path / "p.json"), "--planner", "optimizer", "--velocity-scale", "2",
                 "--out", str(tmp_path / "t2.json")]) == 2  # fmt: skip
    assert "velocity_scale" in capsys.readouterr().err


@pytest.mark.parametrize("name, q", [p for p in paths() if p[0] in ("straight", "sharp corner", "repeats")])
def test_resample_at_a_fixed_rate_lies_on_the_timed_spline(name, q):
    from elmp.robot.joint_path import JointPath
    from elmp.timing import resample

    timed = time_parameterize(q, ROBOT)
    Q, t = resample(q, ROBOT, 500.0)
    assert t.time_from_start[-1] == pytest.approx(timed.duration, abs=1e-12)
    np.testing.assert_allclose(np.diff(t.time_from_start[:-1]), 2e-3, atol=1e-12)
    assert np.array_equal(Q[0], q[0]) and np.array_equal(Q[-1], q[-1])
    assert not t.velocities[[0, -1]].any() and not t.accelerations[[0, -1]].any()
    # the samples are points of the verified curve (the chord-parameter spline through the waypoints)
    spline = JointPath(q, "spline")
    s = np.linspace(0, 1, 20001)
    dense = spline(s)
    far = max(np.abs(dense - x).max(axis=1).min() for x in Q[:: max(1, len(Q) // 50)])
    assert far < 2e-4, name
    # at the waypoints' times the stream passes through the waypoints
    for k in (len(q) // 3, len(q) // 2):
        j = int(np.argmin(np.abs(t.time_from_start - timed.time_from_start[k])))
        if abs(t.time_from_start[j] - timed.time_from_start[k]) < 1e-9:
            np.testing.assert_allclose(Q[j], q[k], atol=1e-6)
    v = np.abs(np.diff(Q, axis=0)) / np.diff(t.time_from_start)[:, None]
    assert (v <= ROBOT.velocity_limits * (1 + 1e-6)).all()


def test_resample_refuses_bad_rates():
    from elmp.timing import resample

    q = next(paths())[1]
    for rate in (0, -5, float("nan"), 1e9):
        with pytest.raises(InputError) as e:
            resample(q, ROBOT, rate)
        assert e.value.field == "rate"


def test_a_timed_file_says_dt_as_its_timing_and_keeps_the_planners_spacing():
    q = next(paths())[1]
    t = with_timing(Trajectory("p", q, dt=0.08), ROBOT)
    d = t.to_dict()
    T = d["time_from_start"]
    assert d["nominal_dt"] == 0.08 and d["dt"] == pytest.approx(T[-1] / (len(q) - 1), rel=1e-12)
    back = Trajectory.from_dict(json.loads(json.dumps(d)))
    assert back.dt == 0.08  # the smoothness metric reads the planner's spacing, as before
    assert Trajectory("p", q, dt=0.08).to_dict()["dt"] == 0.08  # untimed: dt as given


def test_toppra_loads_without_pyplot_and_pyplot_still_works():
    """Timing a path must not pay for matplotlib.pyplot (toppra imports it for plots elmp never
    draws); a later import of pyplot gets the real module, and toppra's plots still reach it."""
    import subprocess
    import sys

    code = ("import sys; from elmp.timing import _toppra; _toppra(); assert 'matplotlib.pyplot' not in sys.modules; "
            "import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot as plt; "
            "import toppra.parametrizer as z; "
            "assert type(plt).__name__ == 'module' and z.plt.figure is plt.figure; print('ok')")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_uniform_dt_meets_every_limit_and_is_tight():
    from elmp.robot.description import PANDA_ACCELERATION as PANDA_ACC
    from elmp.robot.description import PANDA_JERK
    from elmp.robot.description import PANDA_VELOCITY as PANDA_VEL
    from elmp.timing import uniform_dt, uniform_limits_respected

    rng = np.random.default_rng(0)
    traj = np.cumsum(rng.normal(0, 0.05, (50, 7)), axis=0)
    dt = uniform_dt(traj)
    assert uniform_limits_respected(traj, dt)
    assert not uniform_limits_respected(traj, dt * 0.85)  # 0.9 of the limits is used, so 15 % faster breaks one
    v = np.abs(np.diff(traj, axis=0)).max(0) / dt
    a = np.abs(np.diff(traj, 2, axis=0)).max(0) / dt**2
    j = np.abs(np.diff(traj, 3, axis=0)).max(0) / dt**3
    assert (v <= PANDA_VEL).all() and (a <= PANDA_ACC).all() and (j <= PANDA_JERK).all()
