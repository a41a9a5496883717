"""The judgement of one run under the MπNets protocol: its :class:`TrajectoryRecord`.

One run = one problem + the planner's waypoints (T, dof) at ``dt`` (0.08 s) + its timings.
:func:`evaluate_configurations` / :func:`evaluate_trajectory` turn it into a
:class:`TrajectoryRecord`:

- goal errors of the *final* waypoint's TCP (``robot.tcp``) against ``problem.target``:
  position error (m, Euclidean) and orientation error (degrees, geodesic angle
  ``arccos((tr(R_finalᵀ R_target) − 1) / 2)``);
- collisions from :func:`elmp.verification.collision.check_trajectory` (mesh checker, robot +
  the problem's tool, the whole executed path checked continuously; a check that ran out of
  budget is no success);
- ``success`` = position error < 1 cm AND orientation error < 15° AND no env and no self
  collision;
- smoothness: SPARC (:func:`sparc`, padlevel 4, cut-off 10 Hz, amplitude threshold 0.05,
  fs = 1/dt) of the joint-space speed profile ‖Δq‖/dt and of the TCP speed profile ‖Δp‖/dt,
  both from finite differences of the *raw* waypoints; ``smooth`` per :func:`is_smooth`;
- path lengths over the *raw* waypoints (as MπNets / robometrics do): TCP path length
  Σ‖p_{t+1} − p_t‖ (m) and joint path length Σ‖q_{t+1} − q_t‖ (rad);
- solution time (query → complete trajectory) and cold-start time (query → first action), s.

On SPARC's sign: SPARC is minus an arc length, ≈ −1.40 for a minimum-jerk speed profile (the
smoothest usual movement) and more negative the less smooth a movement is (a trapezoidal
profile ≈ −1.87, a constant speed with abrupt start and stop ≈ −2.4, noisy profiles −2.5 …
−6). The protocol — following the MπNets evaluation code — nevertheless calls a trajectory smooth
when SPARC < −1.6 in both spaces, so that under that rule a minimum-jerk profile is *not*
smooth and a noisy one is. :func:`is_smooth` implements the protocol's rule by default
(``convention="mpinets"``, needed to compare with published numbers) and the rule in
Balasubramanian et al.'s sense on request (``convention="sparc"``: smooth when SPARC > −1.6);
records keep both SPARC values so either can be recomputed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from elmp.errors import InputError, require_mapping
from elmp.protocol import DT, ORIENTATION_TOLERANCE_DEG, POSITION_TOLERANCE_M  # noqa: F401 (re-exported)
from elmp.verification.collision import TrajectoryCollision, as_configurations, check_trajectory

SMOOTH_THRESHOLD = -1.6


SMOOTH_CONVENTIONS = ("mpinets", "sparc")


# --------------------------------------------------------------------------- small validators
def _finite(x, where: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise InputError(f"expected a number, got {x!r}", where)
    x = float(x)
    if not math.isfinite(x):
        raise InputError(f"must be finite, got {x}", where)
    return x


def _positive(x, where: str) -> float:
    x = _finite(x, where)
    if x <= 0:
        raise InputError(f"must be positive, got {x}", where)
    return x


def _optional_time(x, where: str) -> float | None:
    if x is None:
        return None
    x = _finite(x, where)
    if x < 0:
        raise InputError(f"must be non-negative, got {x}", where)
    return x


# --------------------------------------------------------------------------- SPARC
def sparc(speed, fs: float, padlevel: int = 4, fc: float = 10.0, amp_th: float = 0.05) -> float:
    """Spectral arc length (SPARC) of a speed profile (Balasubramanian et al. 2015).

    The magnitude of the DFT of the speed profile, zero-padded to
    ``nfft = 2 ** (ceil(log2(T)) + padlevel)`` points, is normalised by its peak; of the
    frequencies ``k fs / nfft`` (k = 0 … nfft−1, the full DFT as in the reference
    implementation) those up to ``fc`` are kept, then the band is cut adaptively to the range
    from the first to the *last* frequency whose normalised magnitude is >= ``amp_th``. SPARC is
    minus the arc length of that curve with frequency normalised by the band's width:
    ``−Σ sqrt((Δf / (f_last − f_first))² + ΔM²)``.

    With fs = 12.5 Hz (dt = 0.08 s) the 10 Hz cut-off lies above the Nyquist frequency, so the
    mirrored half of the spectrum falls inside the band, exactly as in the MπNets evaluation.

    Parameters
    ----------
    speed : array-like, shape (T,)
        Speed profile, T >= 1, finite.
    fs : float
        Sampling frequency (Hz), > 0.
    padlevel : int
        Zero-padding level (>= 0).
    fc : float
        Cut-off frequency (Hz), > 0.
    amp_th : float
        Amplitude threshold in (0, 1).

    Returns
    -------
    float
        SPARC (<= 0; closer to 0 is smoother). 0.0 for a profile that is zero everywhere (no
        movement) or whose band holds a single frequency.
    """
    try:
        v = np.asarray(speed, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"expected a 1-D array of numbers ({e})", "speed") from None
    if v.ndim != 1:
        raise InputError(f"expected a 1-D speed profile, got {np.shape(speed)}", "speed")
    if len(v) == 0:
        raise InputError("expected at least one sample, got none", "speed")
    if not np.all(np.isfinite(v)):
        i = int(np.argmax(~np.isfinite(v)))
        raise InputError(f"must be finite, got {v[i]}", f"speed[{i}]")
    fs = _positive(fs, "fs")
    fc = _positive(fc, "fc")
    amp_th = _finite(amp_th, "amp_th")
    if not 0 < amp_th < 1:
        raise InputError(f"must be in (0, 1), got {amp_th}", "amp_th")
    if isinstance(padlevel, bool) or not isinstance(padlevel, (int, np.integer)) or padlevel < 0:
        raise InputError(f"expected an integer >= 0, got {padlevel!r}", "padlevel")
    nfft = 2 ** (int(math.ceil(math.log2(len(v)))) + int(padlevel))
    mag = np.abs(np.fft.fft(v, nfft))
    peak = mag.max()
    if peak == 0.0:
        return 0.0
    mag = mag / peak
    freq = np.arange(nfft) * (fs / nfft)
    band = freq <= fc
    f, m = freq[band], mag[band]
    above = np.flatnonzero(m >= amp_th)
    if len(above) == 0:  # pragma: no cover - the peak itself is >= amp_th unless it lies above fc
        return 0.0
    f, m = f[above[0] : above[-1] + 1], m[above[0] : above[-1] + 1]
    if len(f) < 2:
        return 0.0
    width = f[-1] - f[0]
    return -float(np.sum(np.sqrt((np.diff(f) / width) ** 2 + np.diff(m) ** 2)))


def is_smooth(
    sparc_joint: float, sparc_ee: float, threshold: float = SMOOTH_THRESHOLD, convention: str = "mpinets"
) -> bool:
    """The smoothness verdict on a trajectory's two SPARC values.

    ``convention="mpinets"`` (default, the protocol's and the MπNets evaluation code's): smooth iff both
    values are < ``threshold``. ``convention="sparc"`` (SPARC's own sense, closer to 0 is
    smoother): smooth iff both are > ``threshold``. See the module docstring."""
    a, b = _finite(sparc_joint, "sparc_joint"), _finite(sparc_ee, "sparc_ee")
    t = _finite(threshold, "threshold")
    if convention == "mpinets":
        return bool(a < t and b < t)
    if convention == "sparc":
        return bool(a > t and b > t)
    raise InputError(f"expected one of {SMOOTH_CONVENTIONS}, got {convention!r}", "convention")


# --------------------------------------------------------------------------- kinematics, profiles
def _robot(robot):
    from elmp.robot.description import default_robot

    return robot or default_robot()


def tcp_poses(configs, robot=None) -> np.ndarray:
    """TCP poses T_world_tcp (T, 4, 4) of configurations (T, dof) (the compiled float64 FK)."""
    from elmp.robot.compiled import fk_frames

    robot = _robot(robot)
    q = as_configurations(configs, robot.dof)
    return fk_frames(robot, q)[:, robot.frame_index(robot.tcp)]


def joint_speed_profile(configs, dt: float = DT) -> np.ndarray:
    """Joint-space speed ‖q_{t+1} − q_t‖ / dt (T−1,) of waypoints (T, dof) (rad/s)."""
    q = as_configurations(configs)
    dt = _positive(dt, "dt")
    return np.linalg.norm(np.diff(q, axis=0), axis=1) / dt


def ee_speed_profile(configs, dt: float = DT, robot=None) -> np.ndarray:
    """TCP speed ‖p_{t+1} − p_t‖ / dt (T−1,) of waypoints (T, dof) (m/s)."""
    dt = _positive(dt, "dt")
    p = tcp_poses(configs, robot)[:, :3, 3]
    return np.linalg.norm(np.diff(p, axis=0), axis=1) / dt


def smoothness(configs, dt: float = DT, robot=None) -> tuple[float | None, float | None]:
    """(SPARC of the joint speed profile, SPARC of the TCP speed profile) at fs = 1/dt.

    ``(None, None)`` for fewer than two waypoints (no speed profile)."""
    q = as_configurations(configs)
    dt = _positive(dt, "dt")
    if len(q) < 2:
        return None, None
    return sparc(joint_speed_profile(q, dt), 1.0 / dt), sparc(ee_speed_profile(q, dt, robot), 1.0 / dt)


def goal_errors(T_final, target) -> tuple[float, float]:
    """(position error in m, orientation error in degrees) of a TCP pose (4,4) against a target
    (:class:`elmp.types.Pose` or (4,4))."""
    from elmp.geometry.transforms import rotation_angle_between_np

    T = np.asarray(T_final, dtype=np.float64)
    G = np.asarray(target.matrix if hasattr(target, "matrix") else target, dtype=np.float64)
    pos = float(np.linalg.norm(T[:3, 3] - G[:3, 3]))
    ang = float(np.degrees(rotation_angle_between_np(T[:3, :3], G[:3, :3])))
    return pos, ang


def joint_path_length(configs) -> float:
    """Σ‖q_{t+1} − q_t‖ (rad) over waypoints (T, dof)."""
    q = as_configurations(configs)
    return float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum())


def ee_path_length(configs, robot=None) -> float:
    """Σ‖p_{t+1} − p_t‖ (m) of the TCP positions of waypoints (T, dof)."""
    p = tcp_poses(configs, robot)[:, :3, 3]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


# --------------------------------------------------------------------------- records
@dataclass(frozen=True)
class TrajectoryRecord:
    """The metrics of one run; JSON-serialisable through :meth:`to_dict`.

    ``has_trajectory`` is False when the planner returned nothing: such a run counts as a
    failure in ``success_rate`` and is left out of every other rate (as robometrics skips
    them). Errors, SPARC values and lengths are None where they are undefined."""

    problem_id: str
    env: str
    hard: bool = False
    planner: str = ""
    has_trajectory: bool = True
    n_waypoints: int = 0
    dt: float = DT
    position_error_m: float | None = None
    orientation_error_deg: float | None = None
    env_collision: bool = False
    self_collision: bool = False
    tool_collision: bool = False
    sparc_joint: float | None = None
    sparc_ee: float | None = None
    smooth: bool = False
    success: bool = False
    ee_path_length_m: float | None = None
    joint_path_length_rad: float | None = None
    solution_time_s: float | None = None
    cold_start_time_s: float | None = None
    collision: dict | None = None  # TrajectoryCollision.to_dict()

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d, where: str = "record") -> TrajectoryRecord:
        d = require_mapping(d, where)
        names = {f.name for f in fields(TrajectoryRecord)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise InputError(f"unknown fields {unknown}", where)
        for key in ("problem_id", "env"):
            if not isinstance(d.get(key), str):
                raise InputError(f"expected a string, got {d.get(key)!r}", f"{where}.{key}")
        return TrajectoryRecord(**d)


def _no_trajectory_record(problem, planner, solution_time_s, cold_start_time_s) -> TrajectoryRecord:
    return TrajectoryRecord(
        problem_id=problem.id,
        env=problem.env,
        hard=bool(problem.hard),
        planner=planner,
        has_trajectory=False,
        solution_time_s=solution_time_s,
        cold_start_time_s=cold_start_time_s,
    )


def evaluate_configurations(
    problem,
    configs,
    dt: float = DT,
    solution_time_s: float | None = None,
    cold_start_time_s: float | None = None,
    planner: str = "",
    checker=None,
    smooth_convention: str = "mpinets",
    deadline: float | None = None,
) -> TrajectoryRecord:
    """Evaluate one run: ``problem`` solved by waypoints ``configs`` (T, dof) every ``dt`` s.

    Parameters
    ----------
    problem : elmp.types.Problem
    configs : array-like (T, dof) or None
        The planner's waypoints, first = the start; None when the planner found nothing.
    dt : float
        Waypoint spacing (s) for the SPARC speed profiles.
    solution_time_s, cold_start_time_s : float, optional
        Query → trajectory and query → first action (s), non-negative.
    planner : str
        Stored in the record.
    checker : MeshCollisionChecker, optional
        Defaults to the shared instance; its robot is the robot evaluated.
    smooth_convention : str
        See :func:`is_smooth`.
    deadline : float, optional
        ``time.monotonic()`` after which the collision check stops (the record then fails).

    Returns
    -------
    TrajectoryRecord
    """
    from elmp.robot.mesh_checker import mesh_checker

    dt = _positive(dt, "dt")
    solution_time_s = _optional_time(solution_time_s, "solution_time_s")
    cold_start_time_s = _optional_time(cold_start_time_s, "cold_start_time_s")
    if smooth_convention not in SMOOTH_CONVENTIONS:
        raise InputError(f"expected one of {SMOOTH_CONVENTIONS}, got {smooth_convention!r}", "smooth_convention")
    if configs is None:
        return _no_trajectory_record(problem, planner, solution_time_s, cold_start_time_s)
    checker = checker or mesh_checker()
    robot = checker.robot
    q = as_configurations(configs, robot.dof)
    col: TrajectoryCollision = check_trajectory(problem, q, checker, deadline=deadline)
    P = tcp_poses(q, robot)
    pos, ang = goal_errors(P[-1], problem.target)
    sj, se = smoothness(q, dt, robot)
    smooth = sj is not None and is_smooth(sj, se, convention=smooth_convention)
    success = pos < POSITION_TOLERANCE_M and ang < ORIENTATION_TOLERANCE_DEG and col.free
    return TrajectoryRecord(
        problem_id=problem.id,
        env=problem.env,
        hard=bool(problem.hard),
        planner=planner,
        has_trajectory=True,
        n_waypoints=len(q),
        dt=dt,
        position_error_m=pos,
        orientation_error_deg=ang,
        env_collision=col.env,
        self_collision=col.self,
        tool_collision=col.tool,
        sparc_joint=sj,
        sparc_ee=se,
        smooth=bool(smooth),
        success=bool(success),
        ee_path_length_m=float(np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1).sum()),
        joint_path_length_rad=joint_path_length(q),
        solution_time_s=solution_time_s,
        cold_start_time_s=cold_start_time_s,
        collision=col.to_dict(),
    )


def evaluate_trajectory(
    problem, trajectory, checker=None, smooth_convention: str = "mpinets", deadline: float | None = None
) -> TrajectoryRecord:
    """:func:`evaluate_configurations` of an :class:`elmp.types.Trajectory` (its waypoints, dt,
    planner, ``planning_time_s`` as solution time and ``first_action_time_s`` as cold-start
    time); ``trajectory=None`` is a run without a solution."""
    if trajectory is None:
        return evaluate_configurations(problem, None, checker=checker)
    if trajectory.problem_id != problem.id:
        raise InputError(
            f"trajectory is for problem {trajectory.problem_id!r}, not {problem.id!r}", "trajectory.problem_id"
        )
    return evaluate_configurations(
        problem,
        trajectory.configurations,
        dt=trajectory.dt,
        solution_time_s=trajectory.planning_time_s,
        cold_start_time_s=trajectory.first_action_time_s,
        planner=trajectory.planner,
        checker=checker,
        smooth_convention=smooth_convention,
        deadline=deadline,
    )
