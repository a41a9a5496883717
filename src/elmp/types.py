"""The small typed values that stages hand each other: Pose, Scene, Problem, Trajectory.

Units are metres and radians, quaternions are (w, x, y, z), obstacle poses are in the robot
base frame (``panda_link0``), tool primitives are in the TCP frame. Each value has a
``to_dict`` / ``from_dict`` pair matching ``docs/formats.md``; ``from_dict`` validates and raises
:class:`elmp.errors.InputError` naming the offending field. Unknown keys are kept in ``extras``
and written back, so files round-trip.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from elmp.errors import (
    InputError,
    as_float,
    as_unit_quaternion,
    as_vector,
    require_key,
    require_mapping,
)
from elmp.geometry.cloud import PointCloud
from elmp.geometry.primitives import Primitive, primitive_from_dict, sample_union_surface, union_sdf
from elmp.geometry.transforms import matrix_to_pose_np, pose_to_matrix_np
from elmp.tools.tool import Tool


@dataclass(frozen=True)
class Pose:
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        return pose_to_matrix_np(self.position, self.quaternion)

    @staticmethod
    def from_matrix(T) -> Pose:
        p, q = matrix_to_pose_np(T)
        return Pose(tuple(p.tolist()), tuple(q.tolist()))

    def to_dict(self) -> dict:
        return {"position": list(self.position), "quaternion": list(self.quaternion)}

    @staticmethod
    def from_dict(d, where: str = "pose") -> Pose:
        """``{"position": [x, y, z], "quaternion": [w, x, y, z]}``, or ``{"matrix": 4x4}`` / a bare
        4x4 list (a rigid transform: rotation orthonormal, last row 0 0 0 1)."""
        if isinstance(d, list):
            d = {"matrix": d}
        if isinstance(d, dict) and "matrix" in d and "position" not in d:
            return Pose.from_rigid(d["matrix"], f"{where}.matrix")
        if not isinstance(d, dict):
            raise InputError('expected {"position": [x, y, z], "quaternion": [w, x, y, z]} or a 4x4 matrix, '
                             f"got {type(d).__name__}", where)  # fmt: skip
        if "position" not in d and "quaternion" not in d:
            raise InputError('expected {"position": [x, y, z], "quaternion": [w, x, y, z]} or {"matrix": 4x4}, got '
                             f"keys {sorted(map(str, d))[:6]}", where)  # fmt: skip
        for k in ("position", "quaternion"):
            if k not in d:
                raise InputError('missing (a pose is {"position": [x, y, z], "quaternion": [w, x, y, z]} or '
                                 '{"matrix": 4x4})', f"{where}.{k}")  # fmt: skip
        return Pose(
            as_vector(d["position"], 3, f"{where}.position"),
            as_unit_quaternion(d["quaternion"], f"{where}.quaternion"),
        )

    @staticmethod
    def from_rigid(m, where: str = "pose.matrix") -> Pose:
        """A Pose from user input that should be a 4x4 rigid transform (InputError naming
        ``where`` otherwise; :meth:`from_matrix` trusts its caller)."""
        from elmp.geometry.transforms import matrix_to_pose_np

        try:
            T = np.asarray(m, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError("expected a 4x4 matrix of numbers", where) from None
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InputError(f"expected a finite 4x4 matrix, got shape {T.shape}", where)
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or \
                not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):  # fmt: skip
            raise InputError("not a rigid transform (rotation orthonormal with det +1, last row 0 0 0 1)", where)
        pos, quat = matrix_to_pose_np(T)
        return Pose(tuple(float(x) for x in pos), tuple(float(x) for x in quat))


@dataclass(frozen=True)
class Scene:
    """A static environment in the robot base frame: a union of posed primitives, and/or a point
    cloud (:class:`elmp.geometry.cloud.PointCloud`, each point a ball of its ``radius``)."""

    obstacles: tuple[Primitive, ...]
    extras: dict = field(default_factory=dict, compare=False)
    cloud: PointCloud | None = field(default=None, hash=False)

    @property
    def has_primitives(self) -> bool:
        return any(not o.is_padding for o in self.obstacles)

    def sdf(self, points) -> np.ndarray:
        """Distance of world points (N,3) to the scene: exact signed distance to the primitives,
        ``‖x − p‖ − radius`` to the cloud (numpy; +inf if empty)."""
        d = union_sdf(self.obstacles, points)
        if self.cloud is not None:
            d = np.minimum(d, self.cloud.distance(points))
        return d

    def sample_surface(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n visible surface points (n,3): uniform by area on the primitives; a cloud's own points
        (with primitives too, in proportion to the cloud's share of an equal-density sampling)."""
        if self.cloud is None:
            return sample_union_surface(self.obstacles, n, rng)
        if not self.has_primitives:
            return self.cloud.sample(n, rng)
        n_cloud = n // 2
        return np.concatenate([self.cloud.sample(n_cloud, rng), sample_union_surface(self.obstacles, n - n_cloud, rng)])

    def mesh(self):
        import trimesh

        return trimesh.util.concatenate([o.mesh() for o in self.obstacles if not o.is_padding])

    def to_dict(self) -> dict:
        d = {**self.extras, "obstacles": [o.to_dict() for o in self.obstacles]}
        if self.cloud is not None:
            d["point_cloud"] = self.cloud.to_dict()
        return d

    @staticmethod
    def from_dict(d, where: str = "scene", base_dir: str | None = None) -> Scene:
        """``{"obstacles": [...]}``, ``{"point_cloud": {...}}`` or both; a relative cloud path is
        resolved against ``base_dir`` (the problem file's folder)."""
        d = require_mapping(d, where)
        cloud = None
        if "point_cloud" in d:
            cloud = PointCloud.from_dict(d["point_cloud"], f"{where}.point_cloud", base_dir)
            obs = d.get("obstacles", [])
        else:
            obs = require_key(d, "obstacles", where)
        if not isinstance(obs, list):
            raise InputError("expected a list of obstacles", f"{where}.obstacles")
        prims = tuple(primitive_from_dict(o, f"{where}.obstacles[{i}]") for i, o in enumerate(obs))
        return Scene(prims, {k: v for k, v in d.items() if k not in ("obstacles", "point_cloud")}, cloud)


PROBLEM_KEYS = ("id", "env", "scene", "tool", "start", "target", "hard", "goal_configuration")
#: optional problem keys elmp reads (kept in ``Problem.extras``; a near miss of one is warned)
OPTIONAL_PROBLEM_KEYS = ("gripper_opening", "allowed_contacts", "velocity_scale", "acceleration_scale")
#: the largest gripper opening a problem may ask (m per finger)
MAX_GRIPPER_OPENING = 0.1


def check_optional_keys(d: dict, where: str) -> None:
    """Validate the optional keys of a problem dict (:data:`OPTIONAL_PROBLEM_KEYS`) that have a
    shape of their own: ``gripper_opening`` a number in [0, 0.1] m; ``allowed_contacts`` a list of
    at most 10,000 pairs of non-empty names."""
    g = d.get("gripper_opening")
    if g is not None:
        g = as_float(g, f"{where}.gripper_opening")
        if not 0.0 <= g <= MAX_GRIPPER_OPENING:
            raise InputError(f"must be in [0, {MAX_GRIPPER_OPENING}] m per finger, got {g}", f"{where}.gripper_opening")
    ac = d.get("allowed_contacts")
    if ac is not None:
        w = f"{where}.allowed_contacts"
        if not isinstance(ac, (list, tuple)) or len(ac) > 10_000:
            raise InputError("expected a list of at most 10,000 [name, name] pairs", w)
        for i, pair in enumerate(ac):
            if (not isinstance(pair, (list, tuple)) or len(pair) != 2
                    or not all(isinstance(n, str) and n and n.isprintable() for n in pair)):  # fmt: skip
                raise InputError(f"expected a [name, name] pair (links, obstacle names, 'tool', '*'), got {pair!r}",
                                 f"{w}[{i}]")  # fmt: skip


class InputWarning(UserWarning):
    """Input that is kept but probably not meant: an unknown key one letter from a known one."""


def warn_near_misses(extras: dict, known, where: str) -> None:
    """Warn (:class:`InputWarning`) of each extra key that looks like a misspelt known key; extra
    keys are kept either way (files may carry their own)."""
    import difflib
    import warnings

    for k in extras:
        if not isinstance(k, str) or k in known:
            continue
        close = difflib.get_close_matches(k, known, n=1, cutoff=0.8)
        if close:
            warnings.warn(f"{where}: unknown key {k!r} kept as an extra; did you mean {close[0]!r}?", InputWarning,
                          stacklevel=3)  # fmt: skip


@dataclass(frozen=True)
class Problem:
    """Move the robot holding ``tool`` from joint configuration ``start`` to TCP pose ``target``."""

    id: str
    env: str
    scene: Scene
    tool: Tool | None
    start: tuple[float, ...]
    target: Pose
    hard: bool = False
    goal_configuration: tuple[float, ...] | None = None
    extras: dict = field(default_factory=dict, compare=False)

    def to_dict(self) -> dict:
        d = dict(self.extras)
        d.update(
            id=self.id,
            env=self.env,
            scene=self.scene.to_dict(),
            tool=None if self.tool is None else self.tool.to_dict(),
            start=list(self.start),
            target=self.target.to_dict(),
            hard=bool(self.hard),
        )
        if self.goal_configuration is not None:
            d["goal_configuration"] = list(self.goal_configuration)
        return d

    @staticmethod
    def from_dict(d, where: str = "problem", robot=None, base_dir: str | None = None) -> Problem:
        """Parse and validate; with ``robot`` (a RobotDescription) joints are checked against limits;
        ``base_dir``: the folder a point cloud's relative ``path`` is relative to."""
        d = require_mapping(d, where)
        pid = require_key(d, "id", where)
        if not isinstance(pid, str) or not pid:
            raise InputError(f"expected a non-empty string, got {pid!r}", f"{where}.id")
        env = require_key(d, "env", where)
        if not isinstance(env, str) or not env:
            raise InputError(f"expected a non-empty string, got {env!r}", f"{where}.env")
        scene = Scene.from_dict(require_key(d, "scene", where), f"{where}.scene", base_dir)
        tool_d = require_key(d, "tool", where)
        tool = None if tool_d is None else Tool.from_dict(tool_d, f"{where}.tool")
        ndof = _default_dof() if robot is None else robot.dof
        start = as_vector(require_key(d, "start", where), ndof, f"{where}.start")
        target = Pose.from_dict(require_key(d, "target", where), f"{where}.target")
        hard = d.get("hard", False)
        if not isinstance(hard, bool):
            raise InputError(f"expected true or false, got {hard!r}", f"{where}.hard")
        goal = d.get("goal_configuration")
        if goal is not None:
            goal = as_vector(goal, ndof, f"{where}.goal_configuration")
        if robot is not None:
            robot.check_within_limits(start, f"{where}.start")
            if goal is not None:
                robot.check_within_limits(goal, f"{where}.goal_configuration")
        check_optional_keys(d, where)
        extras = {k: v for k, v in d.items() if k not in PROBLEM_KEYS}
        return Problem(pid, env, scene, tool, start, target, hard, goal, extras)


def _default_dof() -> int:
    """Joints per configuration when no robot is given: the default robot's
    (:func:`elmp.robot.description.default_robot`)."""
    from elmp.robot.description import default_robot

    return default_robot().dof


TRAJECTORY_FORMAT = "elmp.trajectory/1"


class PlanStatus(str, Enum):
    """The verified outcome of planning one problem: the trajectory file's ``status``.

    ``OK`` only when the whole executed path was checked continuously (mesh bodies, tool and
    self pairs) and reaches the target within 1 cm / 15° with no collision; otherwise why not.
    The first three are verdicts on a path, ``UNVERIFIED`` a path the check could not finish
    within its budget; the rest say why there is none."""

    OK = "ok"
    ENV_COLLISION = "env_collision"
    SELF_COLLISION = "self_collision"
    NOT_REACHED = "not_reached"
    NO_SOLUTION = "no_solution"
    TIMEOUT = "timeout"
    START_INVALID = "start_invalid"
    GOAL_INVALID = "goal_invalid"
    UNREACHABLE_TARGET = "unreachable_target"
    UNVERIFIED = "unverified"
    INVALID_PATH = "invalid_path"

    def __str__(self) -> str:
        return self.value


#: the trajectory-file keys of a :class:`PlanResult`
RESULT_KEYS = ("success", "status", "verified_by", "verifier", "collision", "failure_reason", "planner_success",
               "planner_reason", "max_joint_step_rad", "position_error", "rotation_error_deg")  # fmt: skip


@dataclass(frozen=True)
class PlanResult:
    """The verified outcome of planning one problem, as a trajectory file records it (its keys sit
    at the top level of the trajectory object, :data:`RESULT_KEYS`).

    ``status`` is the continuous check's verdict (:class:`PlanStatus`) and ``success`` is
    ``status is OK``; ``verified_by`` what the path was checked against (``mesh`` bodies, a
    point ``cloud``), ``verifier`` the check's method; ``collision`` where the first collision is
    (env or self pair, waypoint, time along the path) when the status is one; ``failure_reason`` a
    sentence when the path is invalid or absent; ``planner_success`` / ``planner_reason`` the
    planner's own opinion, kept beside the verdict; the path's largest joint step and its final
    errors (m, degrees; None without a path). ``stage`` (which stage of a staged planner produced
    the path), ``planning_time_s`` and ``stage_time_s`` (seconds, per stage) are how it was made:
    the trajectory's own keys, read into the result by :attr:`Trajectory.result` and written by
    the planner, not by the verdict (:meth:`to_dict` leaves them out)."""

    status: PlanStatus
    verified_by: str
    verifier: str
    planner_success: bool = False
    planner_reason: str | None = None
    collision: dict | None = None
    failure_reason: str | None = None
    max_joint_step_rad: float = 0.0
    position_error: float | None = None
    rotation_error_deg: float | None = None
    stage: str | None = None
    planning_time_s: float | None = None
    stage_time_s: dict | None = None

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.OK

    @property
    def verified(self) -> bool:
        """Whether the continuous check finished (every status but ``unverified``: a path it could
        not finish within its budget)."""
        return self.status is not PlanStatus.UNVERIFIED

    def to_dict(self) -> dict:
        """The trajectory-file keys (``collision`` and ``failure_reason`` only when present)."""
        d = {"success": self.success, "status": self.status.value, "verified_by": self.verified_by,
             "verifier": self.verifier, "planner_success": bool(self.planner_success),
             "planner_reason": self.planner_reason, "max_joint_step_rad": self.max_joint_step_rad,
             "position_error": self.position_error, "rotation_error_deg": self.rotation_error_deg}  # fmt: skip
        if self.collision is not None:
            d["collision"] = self.collision
        if self.failure_reason is not None:
            d["failure_reason"] = self.failure_reason
        return d

    @staticmethod
    def from_extras(ex: dict, planning_time_s: float | None = None) -> PlanResult | None:
        """The result a trajectory's keys record; None when it was never verified (no
        ``verified_by``)."""
        if "verified_by" not in ex or ex.get("status") is None:
            return None
        st = ex.get("stage_time_s")
        return PlanResult(
            stage=None if ex.get("stage") is None else str(ex["stage"]), planning_time_s=planning_time_s,
            stage_time_s=dict(st) if isinstance(st, dict) else None,
            status=PlanStatus(ex["status"]), verified_by=str(ex["verified_by"]), verifier=str(ex.get("verifier", "")),
            planner_success=bool(ex.get("planner_success", False)), planner_reason=ex.get("planner_reason"),
            collision=ex.get("collision"), failure_reason=ex.get("failure_reason"),
            max_joint_step_rad=float(ex.get("max_joint_step_rad") or 0.0), position_error=ex.get("position_error"),
            rotation_error_deg=ex.get("rotation_error_deg"),
        )  # fmt: skip


def as_configurations(q, dof: int, where: str) -> np.ndarray:
    """Waypoints (T, dof) float64, T >= 1, finite; a single waypoint (dof,) becomes (1, dof)."""
    try:
        arr = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"expected a list of waypoints of {dof} numbers each, got {q!r:.80}", where) from None
    if arr.ndim == 1 and arr.shape[0] == dof:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise InputError(f"expected a non-empty list of waypoints of {dof} numbers each", where)
    if arr.shape[1] != dof:
        raise InputError(f"expected {dof} joint values per waypoint, got {arr.shape[1]}", f"{where}[0]")
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        t, j = bad[0]
        raise InputError(f"must be finite, got {arr[t, j]}", f"{where}[{t}][{j}]")
    return arr


@dataclass(frozen=True)
class Trajectory:
    """A joint-space path (T,7) sampled every ``dt`` seconds, with how it was made."""

    problem_id: str
    configurations: np.ndarray
    dt: float = 0.08
    planner: str = ""
    planning_time_s: float | None = None
    first_action_time_s: float | None = None
    extras: dict = field(default_factory=dict, compare=False)

    def to_dict(self) -> dict:
        """The ``elmp.trajectory/1`` object. A timed trajectory's ``time_from_start`` is its timing:
        its ``dt`` is derived from it (the mean interval, so that ``dt · (T − 1)`` is the duration;
        deprecated) and the waypoint spacing the planner worked at (``self.dt``, which the
        smoothness metric reads) is kept as ``nominal_dt``."""
        d = dict(self.extras)
        dt = self.dt
        t = d.get("time_from_start")
        n = len(self.configurations)
        if isinstance(t, (list, tuple, np.ndarray)) and len(t) == n and n > 1 and float(t[-1]) > 0:
            dt = float(t[-1]) / (n - 1)
            d["nominal_dt"] = self.dt
        d.update(
            format=TRAJECTORY_FORMAT,
            problem_id=self.problem_id,
            dt=dt,
            configurations=np.asarray(self.configurations).tolist(),
            planner=self.planner,
            planning_time_s=self.planning_time_s,
            first_action_time_s=self.first_action_time_s,
        )
        return d

    @staticmethod
    def from_dict(d, where: str = "trajectory", dof: int | None = None) -> Trajectory:
        """Validate one ``elmp.trajectory/1`` object; unknown keys go to extras (and back out)."""
        dof = _default_dof() if dof is None else int(dof)
        d = require_mapping(d, where)
        prefix = f"{where}." if where else ""
        fmt = d.get("format", TRAJECTORY_FORMAT)
        if fmt != TRAJECTORY_FORMAT:
            raise InputError(f"unsupported format {fmt!r}; expected {TRAJECTORY_FORMAT!r}", f"{prefix}format")
        pid = require_key(d, "problem_id", where)
        if not isinstance(pid, str) or not pid:
            raise InputError(f"expected a non-empty string, got {pid!r}", f"{prefix}problem_id")
        key = "nominal_dt" if d.get("nominal_dt") is not None else "dt"  # (a timed file's dt is derived)
        dt = as_float(d.get(key, 0.08), f"{prefix}{key}")
        if dt <= 0:
            raise InputError(f"must be positive, got {dt}", f"{prefix}{key}")
        q = as_configurations(require_key(d, "configurations", where), dof, f"{prefix}configurations")
        planner = d.get("planner") or ""
        if not isinstance(planner, str):
            raise InputError(f"expected a string, got {planner!r}", f"{prefix}planner")
        times = {}
        for k in ("planning_time_s", "first_action_time_s"):
            v = d.get(k)
            times[k] = None if v is None else as_float(v, f"{prefix}{k}")
        status = d.get("status")
        if status is not None and (not isinstance(status, str) or status not in {s.value for s in PlanStatus}):
            raise InputError(f"unknown status {status!r}; known: {[s.value for s in PlanStatus]}", f"{prefix}status")
        known = (
            "format",
            "problem_id",
            "dt",
            "nominal_dt",
            "configurations",
            "planner",
            "planning_time_s",
            "first_action_time_s",
        )
        extras = {k: v for k, v in d.items() if k not in known}
        return Trajectory(pid, q, dt, planner, times["planning_time_s"], times["first_action_time_s"], extras)

    @property
    def status(self) -> PlanStatus | None:
        """The verified status, when the trajectory has been verified (see PlanStatus)."""
        s = self.extras.get("status")
        return None if s is None else PlanStatus(s)

    @property
    def result(self) -> PlanResult | None:
        """The verified outcome (:class:`PlanResult`), with the stage and times that made it; None
        before verification."""
        return PlanResult.from_extras(self.extras, self.planning_time_s)

    @property
    def success(self) -> bool:
        """A verified success: the continuous check passed the whole path (False when unverified)."""
        r = self.result
        return r is not None and r.success

    @property
    def verified(self) -> bool:
        """Whether the path carries a verdict of the continuous check (:attr:`result`)."""
        return "verified_by" in self.extras

    @property
    def planned(self) -> bool:
        """Whether the planner returned a path (False: a run without one, whose waypoints are only
        the start)."""
        return bool(self.extras.get("has_trajectory", True))

    @property
    def stage(self) -> str | None:
        """Which stage of a staged planner (the hybrid) produced the path, if one did."""
        s = self.extras.get("stage")
        return None if s is None else str(s)

    @property
    def planner_success(self) -> bool:
        """The planner's own opinion of its path (before verification: ``success``)."""
        ex = self.extras
        return bool(ex["planner_success"] if "planner_success" in ex else ex.get("success", False))

    @property
    def planner_reason(self) -> str | None:
        """The planner's own reason for a failure (before verification: ``reason``)."""
        r = self.extras.get("planner_reason", self.extras.get("reason"))
        return None if r is None else str(r)

    def with_result(self, result: PlanResult) -> Trajectory:
        """This trajectory with ``result`` as its verdict (the keys of an earlier one replaced)."""
        import dataclasses

        ex = {k: v for k, v in self.extras.items() if k not in RESULT_KEYS and k not in ("reason",)}
        return dataclasses.replace(self, extras={**ex, **result.to_dict()})
