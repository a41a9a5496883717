"""Time parameterisation: a geometric joint path -> times, velocities and accelerations a
controller can run, within the robot's datasheet velocity, acceleration and jerk limits, at rest
at both ends.

TOPP-RA (``toppra``) finds the time-optimal parameterisation of the clamped cubic spline through
the waypoints at their chord-length parameter (it passes through every waypoint; it is the path
:class:`~elmp.robot.joint_path.JointPath` describes and the verification checks continuously)
under the velocity and acceleration limits, scaled
by ``fraction``. TOPP-RA bounds acceleration, not jerk; the result is sampled at the waypoints
and, where the finite-difference jerk between waypoints exceeds the limit, the acceleration
bounds are lowered and the path parameterised again (each round halves the excess). A path
whose excess survives those rounds (waypoints crowded near a stop, as a closed-loop policy's are)
is slowed uniformly: scaling time by k divides velocities by k, accelerations by k² and the
finite-difference jerk by k³, so k = excess^(1/3) meets every limit exactly and any path can be
timed; the same slowing (k = excess^(1/2)) takes out a finite-difference acceleration over the limit
(TOPP-RA bounds the acceleration at its grid points only: into a stop the mean deceleration between
the last two waypoints can exceed it). :func:`check_limits` is the independent check: finite
differences of the returned samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from elmp.errors import InputError
from elmp.robot.joint_path import chord_parameter, dedupe


@dataclass(frozen=True)
class TimedPath:
    """``time_from_start`` (T,) s, ``velocities`` / ``accelerations`` (T, dof) at the waypoints."""

    time_from_start: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.time_from_start[-1])

    def to_dict(self) -> dict:
        return {
            "time_from_start": [round(float(t), 6) for t in self.time_from_start],
            "velocities": np.round(self.velocities, 6).tolist(),
            "accelerations": np.round(self.accelerations, 6).tolist(),
        }


def _limits(robot, fraction: float, velocity_scale: float = 1.0, acceleration_scale: float = 1.0):
    if robot.acceleration_limits is None or robot.jerk_limits is None:
        raise InputError(f"robot {robot.name!r} has no acceleration / jerk limits to time a path with", "robot")
    for name, v in (("velocity_scale", velocity_scale), ("acceleration_scale", acceleration_scale)):
        check_scale(v, name)
    a = fraction * acceleration_scale
    return fraction * velocity_scale * robot.velocity_limits, a * robot.acceleration_limits, a * robot.jerk_limits


def uniform_dt(configurations, robot=None, fraction: float = 0.9, min_dt: float = 0.02) -> float:
    """The waypoint spacing of a fixed-step path (expert data, the baselines' paths): the smallest
    dt >= ``min_dt`` for which the finite differences of ``configurations`` (T, dof) respect
    ``fraction`` of the robot's velocity, acceleration and jerk limits
    (|Δq|/dt ≤ f·v, |Δ²q|/dt² ≤ f·a, |Δ³q|/dt³ ≤ f·j for every joint). The executed timing is
    :func:`time_parameterize`'s."""
    from elmp.robot.description import default_robot

    robot = robot or default_robot()
    vel, acc, jerk = _limits(robot, fraction)
    q = np.asarray(configurations, dtype=np.float64)
    d1, d2, d3 = (np.abs(np.diff(q, k, axis=0)).max(axis=0, initial=0.0) for k in (1, 2, 3))
    return max(
        float(min_dt), float(np.max(d1 / vel)), float(np.max(np.sqrt(d2 / acc))), float(np.max(np.cbrt(d3 / jerk)))
    )


def uniform_limits_respected(configurations, dt: float, robot=None, slack: float = 1.0) -> bool:
    """Whether waypoints ``configurations`` (T, dof) ``dt`` apart respect ``slack`` times the robot's
    velocity, acceleration and jerk limits in finite differences (to 1e-9)."""
    from elmp.robot.description import default_robot

    robot = robot or default_robot()
    vel, acc, jerk = _limits(robot, float(slack))
    q = np.asarray(configurations, dtype=np.float64)
    v, a, j = (np.abs(np.diff(q, k, axis=0)) / dt**k for k in (1, 2, 3))
    return bool((v <= vel + 1e-9).all() and (a <= acc + 1e-9).all() and (j <= jerk + 1e-9).all())


def check_scale(value, name: str) -> float:
    """A velocity / acceleration scaling factor: a number in (0, 1] (MoveIt's convention)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"must be a number in (0, 1], got {value!r}", name) from None
    if not 0.0 < v <= 1.0:
        raise InputError(f"must be in (0, 1], got {value!r}", name)
    return v


def scales_of(own, velocity_scale: float | None = None, acceleration_scale: float | None = None,
              where: str = "") -> dict[str, float]:  # fmt: skip
    """The scaling factors to time with: the given ones, else those ``own`` records (a problem's
    or a trajectory file's ``velocity_scale`` / ``acceleration_scale`` keys), else 1 — each
    checked by :func:`check_scale` (a recorded one named with the ``where`` prefix)."""
    out = {}
    for name, given in (("velocity_scale", velocity_scale), ("acceleration_scale", acceleration_scale)):
        out[name] = check_scale(own.get(name, 1.0), f"{where}{name}") if given is None else check_scale(given, name)
    return out


def time_parameterize(configurations, robot, fraction: float = 0.9, max_rounds: int = 4, velocity_scale: float = 1.0,
                      acceleration_scale: float = 1.0) -> TimedPath:  # fmt: skip
    """configurations (T, dof) -> TimedPath within ``fraction`` of the robot's datasheet limits
    (see the module docstring), the velocity limits times ``velocity_scale`` and the acceleration
    and jerk limits times ``acceleration_scale`` (both in (0, 1], as MoveIt's scaling factors);
    one waypoint (or none that differ) is at rest at time 0. ``max_rounds`` rounds of lowered
    acceleration bounds, then uniform slowing if still needed."""
    q = np.asarray(configurations, dtype=np.float64)
    return timed_path(q, *_limits(robot, fraction, velocity_scale, acceleration_scale), max_rounds)


def timed_path(q: np.ndarray, vel: np.ndarray, acc: np.ndarray, jerk: np.ndarray, max_rounds: int = 4) -> TimedPath:
    """:func:`time_parameterize` of waypoints ``q`` (T, dof) float64 under these limits (already
    scaled): the computation alone, on plain arrays (what a timing worker process runs)."""
    T, dof = q.shape
    timed = _timed_limits(q, vel, acc, jerk, max_rounds)
    if timed is None:
        z = np.zeros((T, dof))
        return TimedPath(np.zeros(T), z, z.copy())
    _, _, owner, t_u, v_u, a_u = timed
    return TimedPath(t_u[owner], v_u[owner], a_u[owner])


def resample(configurations, robot, rate: float, fraction: float = 0.9, velocity_scale: float = 1.0,
             acceleration_scale: float = 1.0) -> tuple[np.ndarray, TimedPath]:  # fmt: skip
    """The timed path of :func:`time_parameterize` sampled every ``1 / rate`` seconds (and at its
    end) -> (configurations (N, dof), TimedPath): points of the very curve that was verified (the
    spline through the waypoints) at the times the parameterisation reaches them — a fixed-rate
    stream for a controller (e.g. 1 kHz). The first and last points are the waypoints exactly, at
    rest."""
    rate = float(rate)
    if not (math.isfinite(rate) and 0 < rate <= 10_000):
        raise InputError(f"must be a rate in (0, 10000] Hz, got {rate!r}", "rate")
    q = np.asarray(configurations, dtype=np.float64)
    timed = _timed(q, robot, fraction, 4, velocity_scale, acceleration_scale)
    if timed is None:
        z = np.zeros((1, q.shape[1]))
        return q[:1].copy(), TimedPath(np.zeros(1), z, z.copy())
    traj, k, _, t_u, _, _ = timed
    end = float(t_u[-1])
    n = int(math.floor(end * rate + 1e-9))
    if n + 1 > 2_000_000:
        raise InputError(f"{end:.1f} s at {rate:g} Hz is over 2,000,000 points; lower the rate", "rate")
    t = np.arange(n + 1) / rate
    if end - t[-1] > 1e-9:
        t = np.append(t, end)
    s = np.clip(t / k, 0.0, float(traj.duration))
    Q, V, A = traj(s), traj(s, 1) / k, traj(s, 2) / k**2
    Q[0], Q[-1] = q[0], q[-1]
    V[[0, -1]], A[[0, -1]] = 0.0, 0.0
    return Q, TimedPath(t, V, A)


def _toppra():
    """``toppra``, imported without importing ``matplotlib.pyplot`` (1.5–2 s of every cold
    ``elmp plan``): toppra's modules import pyplot at load time only for plotting helpers elmp
    never calls. While toppra is first imported they get a stand-in that imports the real pyplot
    on first use; afterwards ``matplotlib.pyplot`` imports normally."""
    import sys
    import types

    if "toppra" in sys.modules or "matplotlib.pyplot" in sys.modules:
        import toppra

        return toppra

    class _LazyPyplot(types.ModuleType):
        def __getattr__(self, name):
            import importlib

            if sys.modules.get("matplotlib.pyplot") is self:
                del sys.modules["matplotlib.pyplot"]
            return getattr(importlib.import_module("matplotlib.pyplot"), name)

    stand_in = _LazyPyplot("matplotlib.pyplot")
    sys.modules["matplotlib.pyplot"] = stand_in
    try:
        import toppra
        import toppra.algorithm  # noqa: F401  (every toppra module that imports pyplot, while the stand-in is there)
        import toppra.constraint  # noqa: F401
    finally:
        if sys.modules.get("matplotlib.pyplot") is stand_in:
            del sys.modules["matplotlib.pyplot"]
    return toppra


def _timed(q: np.ndarray, robot, fraction: float, max_rounds: int, velocity_scale: float, acceleration_scale: float):
    """TOPP-RA on the spline through the distinct waypoints of ``q`` -> (trajectory, uniform
    slow-down k ≥ 1, owner (T,) distinct-waypoint index of each waypoint, times, velocities and
    accelerations at the distinct waypoints), or None when no two waypoints differ. The timed
    curve is ``trajectory(t / k)``."""
    return _timed_limits(q, *_limits(robot, fraction, velocity_scale, acceleration_scale), max_rounds)


def _timed_limits(q: np.ndarray, vel: np.ndarray, acc: np.ndarray, jerk: np.ndarray, max_rounds: int):
    """:func:`_timed` under these (scaled) limits."""
    toppra = _toppra()
    algo, constraint = toppra.algorithm, toppra.constraint

    u, owner = dedupe(q)
    if len(u) < 2:
        return None
    toppra.setup_logging("WARNING")
    s = chord_parameter(u)
    # the path JointPath(q, "spline") describes and the verification checks (elmp.robot.joint_path)
    path = toppra.SplineInterpolator(s, u, bc_type="clamped")  # zero path velocity at both ends
    a_lim = acc.copy()
    grid = timing_grid(s)
    for _ in range(max_rounds):
        cons = _constraints(constraint, vel, a_lim)
        inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        traj = inst.compute_trajectory(0, 0)
        if traj is None:
            raise InputError("the path cannot be timed within the limits (TOPP-RA found no solution)", "configurations")
        t_u = _times_at(inst, s)
        v_u, a_u = traj(t_u, 1), traj(t_u, 2)
        v_u[[0, -1]] = 0.0
        a_u[[0, -1]] = 0.0
        excess = _jerk_excess(t_u, a_u, jerk)
        if excess <= 1.0:
            break
        a_lim = a_lim / np.sqrt(2.0)  # jerk ~ acceleration / switching time, which grows as accelerations fall
    # the finite-difference acceleration between samples too (what check_limits measures): TOPP-RA
    # bounds the acceleration at its grid points, and into a stop the mean between the last two
    # waypoints can exceed it (1 of 100 held-out hybrid paths by 1.6x)
    acc_excess = _rate_excess(t_u, v_u, acc)
    k = 1.0
    if excess > 1.0 or acc_excess > 1.0:  # uniform slowing (module docstring); the margin absorbs rounding
        k = max(excess ** (1.0 / 3.0), acc_excess**0.5) * (1.0 + 1e-6)
        t_u, v_u, a_u = t_u * k, v_u / k, a_u / k**2
    return traj, k, owner, t_u, v_u, a_u


#: TOPP-RA's grid: the waypoints, this many evenly spaced points, and END_POINTS halving towards each
#: end (a coarser grid plans a few ms faster and times every path a few per cent slower: the choice
#: and its measurements are in reports/speed, fourteenth session)
GRID_POINTS = 200
END_POINTS = 6


def timing_grid(s: np.ndarray) -> np.ndarray:
    """TOPP-RA's grid for waypoint parameters ``s`` (0 … 1): the waypoints, :data:`GRID_POINTS`
    evenly spaced points, and points at 1/2, 1/4, … 1/2^END_POINTS of the first and last
    segments from the ends. The clamped spline's path velocity vanishes at both ends (q' -> 0 with
    q'' large there); on an even grid TOPP-RA's forward pass can then leave a near-zero path
    velocity at the last interior grid point (toppra issue #104, a known failure), and the last
    interval is timed at tens of seconds; grid points crowding towards the ends take that out
    (``tests/test_timing.py`` holds a path it happened to).

    An even point within a quarter of its spacing of a waypoint or an end point is left out: two
    grid points a rounding error apart (k/99 beside a waypoint at 1/9) make TOPP-RA's constant
    path acceleration over that interval, and the joint accelerations it reports there, enormous."""
    halves = 0.5 ** np.arange(1, END_POINTS + 1)
    fixed = np.unique(np.concatenate([s, s[1] * halves, 1.0 - (1.0 - s[-2]) * halves]))
    even = np.linspace(0.0, 1.0, GRID_POINTS)
    i = np.clip(np.searchsorted(fixed, even), 1, len(fixed) - 1)
    near = np.minimum(np.abs(even - fixed[i - 1]), np.abs(fixed[i] - even))
    return np.union1d(fixed, even[near > 0.25 / (GRID_POINTS - 1)])


_CONSTRAINTS: dict = {}


def _constraints(constraint, vel: np.ndarray, acc: np.ndarray) -> list:
    """toppra's joint velocity and acceleration constraints for these limits, built once per process
    (they hold only the limits; building one formats every limit into a log string, ~1 ms)."""
    key = (vel.tobytes(), acc.tobytes())
    if key not in _CONSTRAINTS:
        if len(_CONSTRAINTS) > 64:
            _CONSTRAINTS.clear()
        _CONSTRAINTS[key] = [constraint.JointVelocityConstraint(np.stack([-vel, vel], 1)),
                             constraint.JointAccelerationConstraint(np.stack([-acc, acc], 1))]  # fmt: skip
    return _CONSTRAINTS[key]


def _rate_excess(t: np.ndarray, x: np.ndarray, limit: np.ndarray) -> float:
    """The largest ratio to ``limit`` of the finite-difference rate of ``x`` (T, dof) between samples at ``t``."""
    r = np.abs(np.diff(x, axis=0)) / np.maximum(np.diff(t), 1e-9)[:, None]
    return float((r / limit).max(initial=0.0))


def _jerk_excess(t: np.ndarray, a: np.ndarray, jerk: np.ndarray) -> float:
    """The largest ratio of the finite-difference jerk between samples to the limit."""
    return _rate_excess(t, a, jerk)


def _times_at(inst, s: np.ndarray) -> np.ndarray:
    """Times at path parameters ``s`` from TOPP-RA's gridded solution (path velocity ``sd_vec`` at
    the grid points, constant path acceleration per interval: Δt = 2 Δs / (ṡ_i + ṡ_{i+1}))."""
    grid = np.asarray(inst.problem_data.gridpoints, dtype=np.float64)
    sd = np.sqrt(np.maximum(np.asarray(inst.problem_data.sd_vec, dtype=np.float64) ** 2, 0.0))
    mean = sd[:-1] + sd[1:]
    dt = 2 * np.diff(grid) / np.maximum(mean, 1e-12)
    t_grid = np.concatenate([[0.0], np.cumsum(dt)])
    return np.interp(s, grid, t_grid)


def check_limits(timed: TimedPath, configurations, robot, tol: float = 1e-6) -> dict:
    """Independent check by finite differences of the samples: the largest ratio of velocity,
    acceleration and jerk to the robot's limits, and whether both ends are at rest."""
    q = np.asarray(configurations, dtype=np.float64)
    t = timed.time_from_start
    dt = np.diff(t)
    moving = dt > 1e-12
    v_fd = np.abs(np.diff(q, axis=0)[moving]) / dt[moving, None]
    a_fd = np.abs(np.diff(timed.velocities, axis=0)[moving]) / dt[moving, None]
    j_fd = np.abs(np.diff(timed.accelerations, axis=0)[moving]) / dt[moving, None]

    def ratio(x, lim):
        return float((x / lim).max(initial=0.0))

    return {
        "velocity": max(ratio(v_fd, robot.velocity_limits), ratio(np.abs(timed.velocities), robot.velocity_limits)),
        "acceleration": max(ratio(a_fd, robot.acceleration_limits),
                            ratio(np.abs(timed.accelerations), robot.acceleration_limits)),
        "jerk": ratio(j_fd, robot.jerk_limits),
        "at_rest": bool(np.abs(timed.velocities[[0, -1]]).max() <= tol),
        "monotonic": bool((dt >= 0).all()),
    }  # fmt: skip


def with_timing(trajectory, robot=None, velocity_scale: float = 1.0, acceleration_scale: float = 1.0,
                timed: TimedPath | None = None):  # fmt: skip
    """``trajectory`` (:class:`elmp.types.Trajectory`) with ``joint_names``, ``time_from_start``,
    ``velocities`` and ``accelerations`` in its extras (a run without a path: the start, at rest),
    timed at ``velocity_scale`` / ``acceleration_scale`` of the limits (recorded beside them when
    not 1); ``timed``: the :func:`time_parameterize` of its configurations at those scales,
    computed already (a timing worker's, :mod:`elmp.planning.timing_worker`)."""
    import dataclasses

    from elmp.robot.description import default_robot

    robot = robot or default_robot()
    q = np.asarray(trajectory.configurations, dtype=np.float64)
    if not trajectory.planned:
        timed = TimedPath(np.zeros(len(q)), np.zeros_like(q), np.zeros_like(q))
    elif timed is None:
        timed = time_parameterize(q, robot, velocity_scale=velocity_scale, acceleration_scale=acceleration_scale)
    elif len(timed.time_from_start) != len(q):
        raise ValueError(f"a timing of {len(timed.time_from_start)} waypoints for a path of {len(q)}")
    ex = dict(trajectory.extras, joint_names=list(robot.joint_names), **timed.to_dict())
    for key, v in (("velocity_scale", velocity_scale), ("acceleration_scale", acceleration_scale)):
        if v != 1.0:
            ex[key] = float(v)
        else:
            ex.pop(key, None)
    return dataclasses.replace(trajectory, extras=ex)


def timed_path_of(trajectory) -> TimedPath:
    """The TimedPath stored in a trajectory's extras, checked against its configurations: one
    time, velocity and acceleration row per waypoint, finite, times from 0 and never decreasing
    (InputError naming the field otherwise)."""
    ex = trajectory.extras
    q = np.asarray(trajectory.configurations, dtype=np.float64)
    T, dof = q.shape
    arrays = {}
    for k, shape in (("time_from_start", (T,)), ("velocities", (T, dof)), ("accelerations", (T, dof))):
        if k not in ex:
            raise InputError(f"the trajectory of {trajectory.problem_id} has no {k!r} (plan it with elmp plan)", k)
        try:
            a = np.asarray(ex[k], dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError("expected an array of numbers", k) from None
        if a.shape != shape:
            raise InputError(f"expected shape {shape} (one row per configuration), got {a.shape}", k)
        if not np.isfinite(a).all():
            raise InputError("must be finite", k)
        arrays[k] = a
    t = arrays["time_from_start"]
    if T and abs(t[0]) > 1e-9:
        raise InputError(f"must start at 0, got {t[0]}", "time_from_start")
    if (np.diff(t) < 0).any():
        i = int(np.argmax(np.diff(t) < 0)) + 1
        raise InputError(f"must never decrease, got {t[i - 1]} then {t[i]}", f"time_from_start[{i}]")
    return TimedPath(t, arrays["velocities"], arrays["accelerations"])


def reverified_for_export(trajectory, problem=None, robot=None, velocity_scale: float | None = None,
                          acceleration_scale: float | None = None):  # fmt: skip
    """What ``elmp export`` writes -> (trajectory, a note for the user).

    With ``problem``: the path is verified again from scratch (:func:`elmp.verification.verify.
    verify`: steps bounded, the executed path checked continuously) and timed anew from the
    verified configurations — the file's own verdict and timing are not trusted. Without it (the
    caller's ``--trust-file``): the file's configurations must lie within the joint limits and its
    timing arrays must match them (:func:`timed_path_of`); a path without timing is timed.
    ``velocity_scale`` / ``acceleration_scale`` (None: the file's own, else 1) retime the path."""
    from elmp.robot.description import default_robot

    robot = robot or default_robot()
    scales = scales_of(trajectory.extras, velocity_scale, acceleration_scale)
    retime = velocity_scale is not None or acceleration_scale is not None
    if problem is not None:
        from elmp.verification.verify import verify

        v, _ = verify(problem, trajectory)
        if not v.success:
            return v, f"status {v.status}"
        return with_timing(v, robot, **scales), (f"verified again here ({v.extras.get('verifier')}), timed within "
                                                  f"the limits{_scaled(scales)}")  # fmt: skip
    robot.check_within_limits(trajectory.configurations, "configurations")
    if "time_from_start" not in trajectory.extras or retime:
        return with_timing(trajectory, robot, **scales), f"not verified (--trust-file); timed here{_scaled(scales)}"
    timed_path_of(trajectory)
    return trajectory, "not verified (--trust-file); the file's own timing"


def at_rate(trajectory, rate: float, robot=None):
    """A verified, timed trajectory resampled every ``1 / rate`` s (:func:`resample`) at its own
    scaling factors: the stream ``elmp export --rate`` writes (``rate_hz`` recorded)."""
    import dataclasses

    from elmp.robot.description import default_robot

    robot = robot or default_robot()
    scales = scales_of(trajectory.extras)
    Q, timed = resample(trajectory.configurations, robot, rate, **scales)
    ex = dict(trajectory.extras, **timed.to_dict(), rate_hz=float(rate), waypoints=len(trajectory.configurations))
    return dataclasses.replace(trajectory, configurations=Q, extras=ex)


def _scaled(scales: dict) -> str:
    if scales["velocity_scale"] == 1.0 and scales["acceleration_scale"] == 1.0:
        return ""
    return f" x {scales['velocity_scale']:g} velocity, x {scales['acceleration_scale']:g} acceleration"


EXPORT_FORMATS = ("moveit", "csv")


def export_text(trajectory, fmt: str, frame_id: str | None = None) -> str:
    """A timed trajectory as a MoveIt ``moveit_msgs/RobotTrajectory`` YAML document (ROS 2 time
    fields ``sec`` / ``nanosec``; ``frame_id`` default: the default robot's base link) or a CSV
    (time, then positions, velocities, accelerations per joint)."""
    if frame_id is None:
        from elmp.robot.description import default_robot

        frame_id = default_robot().frame_names[0]
    if fmt not in EXPORT_FORMATS:
        raise InputError(f"unknown format {fmt!r}; known: {', '.join(EXPORT_FORMATS)}", "format")
    timed = timed_path_of(trajectory)
    dof = timed.velocities.shape[1]
    names = trajectory.extras.get("joint_names") or [f"joint{i + 1}" for i in range(dof)]
    if not isinstance(names, list) or len(names) != dof or not all(isinstance(n, str) and n for n in names):
        raise InputError(f"expected {dof} joint names (strings), got {str(names)[:80]}", "joint_names")
    q = np.asarray(trajectory.configurations, dtype=np.float64)
    if fmt == "csv":
        head = ["time_from_start"] + names + [f"{n}_velocity" for n in names] + [f"{n}_acceleration" for n in names]
        rows = [",".join(head)]
        for t, p, v, a in zip(timed.time_from_start, q, timed.velocities, timed.accelerations):
            rows.append(",".join(repr(float(x)) for x in [t, *p, *v, *a]))  # (exact: the start is the start)
        return "\n".join(rows) + "\n"
    import yaml

    points = []
    for t, p, v, a in zip(timed.time_from_start, q, timed.velocities, timed.accelerations):
        sec = int(np.floor(t))
        points.append({"positions": [float(x) for x in p], "velocities": [float(x) for x in v],
                       "accelerations": [float(x) for x in a], "effort": [],
                       "time_from_start": {"sec": sec, "nanosec": int(round((t - sec) * 1e9))}})  # fmt: skip
    header = {"frame_id": frame_id}
    doc = {"joint_trajectory": {"header": header, "joint_names": names, "points": points},
           "multi_dof_joint_trajectory": {"header": dict(header), "joint_names": [], "points": []}}  # fmt: skip
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
