"""Collision checking of whole trajectories for evaluation and verification.

:func:`check_trajectory` checks the path a controller executes — the cubic spline through the
waypoints that the time parameterisation follows — *continuously* (:mod:`elmp.robot.swept`:
conservative advancement on exact mesh distances, no sampling gap) with the mesh-based bodies of
:class:`elmp.robot.mesh_checker.MeshCollisionChecker` (convex-hull link meshes + the problem's
exact tool primitives against the scene's exact primitives or its cloud), independent of the
sphere model the planners optimise against. (MπNets' protocol checks the waypoints after 3×
linear interpolation, :func:`interpolate`; that misses sweeps between distant waypoints, so no
verdict here uses it.) It reports env and self collisions separately, the waypoint after which
each first happens and the bodies and obstacles involved (tool included).

An independent pybullet world is in :mod:`elmp.verification.bullet` (the deploy camera renders
it), the study of how often the checkers agree in :mod:`elmp.evaluation.agreement`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from elmp.errors import InputError
from elmp.protocol import INTERPOLATION_FACTOR


# --------------------------------------------------------------------------- input validation
def as_configurations(configs, dof: int | None = None, where: str = "configs") -> np.ndarray:
    """Validate a joint-space path: array-like (T, dof), T >= 1, finite -> float64 (T, dof).

    Raises :class:`InputError` naming ``where`` (and the offending waypoint / joint)."""
    try:
        q = np.asarray(configs, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"expected a (T, {dof or 'dof'}) array of numbers ({e})", where) from None
    if q.ndim != 2:
        raise InputError(f"expected a 2-D (T, {dof or 'dof'}) array, got shape {q.shape}", where)
    if len(q) == 0:
        raise InputError("expected at least one configuration, got none", where)
    if dof is not None and q.shape[1] != dof:
        raise InputError(f"expected {dof} joint values per configuration, got shape {q.shape}", where)
    bad = ~np.isfinite(q)
    if bad.any():
        t, j = np.argwhere(bad)[0]
        raise InputError(f"must be finite, got {q[t, j]}", f"{where}[{t}][{j}]")
    return q


def _as_factor(factor) -> int:
    if isinstance(factor, bool) or not isinstance(factor, (int, np.integer)) or factor < 1:
        raise InputError(f"expected an integer >= 1, got {factor!r}", "factor")
    return int(factor)


# --------------------------------------------------------------------------- interpolation
def interpolate(configs, factor: int = INTERPOLATION_FACTOR) -> np.ndarray:
    """Linear joint-space interpolation, ``factor`` configurations per segment.

    Parameters
    ----------
    configs : array-like, shape (T, dof)
        Waypoints, T >= 1.
    factor : int
        Configurations per segment (>= 1); 1 returns the waypoints unchanged.

    Returns
    -------
    np.ndarray, shape (factor * (T - 1) + 1, dof)
        Row ``factor * i + k`` is ``q_i + (k / factor) (q_{i+1} - q_i)`` for k = 0..factor-1;
        the last row is the last waypoint. Every waypoint appears exactly.
    """
    q = as_configurations(configs)
    f = _as_factor(factor)
    if len(q) == 1 or f == 1:
        return q.copy()
    s = np.arange(f, dtype=np.float64) / f  # (f,)
    seg = q[:-1, None, :] + s[None, :, None] * (q[1:] - q[:-1])[:, None, :]  # (T-1, f, dof)
    return np.concatenate([seg.reshape(-1, q.shape[1]), q[-1:]], axis=0)


# --------------------------------------------------------------------------- trajectories
@dataclass(frozen=True)
class TrajectoryCollision:
    """The mesh checker's verdict on one trajectory's path.

    Indices ``first_*_index`` count configurations of the checked sequence: ``i // factor`` is
    the waypoint the collision follows (the continuous check reports waypoints, ``factor`` 1;
    records of the old 3x-interpolated check have ``factor`` 3). Bodies are link names or ``tool[j]``
    (primitive j of the problem's tool); obstacles are indices into ``problem.scene.obstacles``.
    """

    env: bool
    self: bool
    first_env_index: int | None
    first_self_index: int | None
    n_checked: int
    factor: int = INTERPOLATION_FACTOR
    env_pairs: tuple[tuple[str, int], ...] = ()  # distinct (body, obstacle index)
    self_pairs: tuple[tuple[str, str], ...] = ()  # distinct (body, body)
    n_env_configurations: int = 0
    n_self_configurations: int = 0
    first_env_pair: tuple[str, int] | None = None  # (body, obstacle index) at first_env_index
    first_self_pair: tuple[str, str] | None = None  # (body, body) at first_self_index
    #: ``interpolated-3x`` (the discrete check of earlier records) or ``continuous-<kinds>``, the
    #: curves :func:`check_trajectory` checked (``continuous-spline+linear`` by default)
    method: str = "interpolated-3x"
    certified: bool = True  # False: the continuous check ran out of budget (not verified)
    first_env_s: float | None = None  # path parameter of the first collision, in [0, 1]
    first_self_s: float | None = None
    n_queries: int = 0  # exact distance queries the continuous check made
    #: why the path is no valid motion of the problem at all (it does not start at the problem's
    #: start, or leaves the joint limits), or None
    invalid: str | None = None

    @property
    def free(self) -> bool:
        return self.certified and self.invalid is None and not (self.env or self.self)

    @property
    def env_bodies(self) -> tuple[str, ...]:
        return tuple(sorted({b for b, _ in self.env_pairs}))

    @property
    def env_obstacles(self) -> tuple[int, ...]:
        return tuple(sorted({o for _, o in self.env_pairs}))

    @property
    def tool_env(self) -> bool:
        """The tool (not only the arm) touched an obstacle."""
        return any(b.startswith("tool[") for b, _ in self.env_pairs)

    @property
    def tool_self(self) -> bool:
        """The tool touched a link it may not touch (all but hand, fingers, link7/8)."""
        return any(a.startswith("tool[") or b.startswith("tool[") for a, b in self.self_pairs)

    @property
    def tool(self) -> bool:
        """Any collision involving the tool (the paper's Table III tool collision)."""
        return self.tool_env or self.tool_self

    def to_dict(self) -> dict:
        return {
            "env": bool(self.env),
            "self": bool(self.self),
            "first_env_index": self.first_env_index,
            "first_self_index": self.first_self_index,
            "n_checked": int(self.n_checked),
            "factor": int(self.factor),
            "n_env_configurations": int(self.n_env_configurations),
            "n_self_configurations": int(self.n_self_configurations),
            "env_pairs": [[b, int(o)] for b, o in self.env_pairs],
            "self_pairs": [[a, b] for a, b in self.self_pairs],
            "first_env_pair": None if (fe := self.first_env_pair) is None else [fe[0], int(fe[1])],
            "first_self_pair": None if self.first_self_pair is None else list(self.first_self_pair),
            "tool_collision": bool(self.tool),
            "method": self.method,
            "certified": bool(self.certified),
            "first_env_s": self.first_env_s,
            "first_self_s": self.first_self_s,
            "n_queries": int(self.n_queries),
            "invalid": self.invalid,
        }

    @staticmethod
    def from_dict(d, where: str = "collision") -> TrajectoryCollision:
        from elmp.errors import require_key, require_mapping

        d = require_mapping(d, where)
        return TrajectoryCollision(
            env=bool(require_key(d, "env", where)),
            self=bool(require_key(d, "self", where)),
            first_env_index=d.get("first_env_index"),
            first_self_index=d.get("first_self_index"),
            n_checked=int(require_key(d, "n_checked", where)),
            factor=int(d.get("factor", INTERPOLATION_FACTOR)),
            env_pairs=tuple((str(b), int(o)) for b, o in d.get("env_pairs", [])),
            self_pairs=tuple((str(a), str(b)) for a, b in d.get("self_pairs", [])),
            n_env_configurations=int(d.get("n_env_configurations", 0)),
            n_self_configurations=int(d.get("n_self_configurations", 0)),
            first_env_pair=None if d.get("first_env_pair") is None else (str(d["first_env_pair"][0]),
                                                                         int(d["first_env_pair"][1])),
            first_self_pair=None if d.get("first_self_pair") is None else tuple(map(str, d["first_self_pair"])),
            method=str(d.get("method", "interpolated-3x")),
            certified=bool(d.get("certified", True)),
            first_env_s=None if d.get("first_env_s") is None else float(d["first_env_s"]),
            first_self_s=None if d.get("first_self_s") is None else float(d["first_self_s"]),
            n_queries=int(d.get("n_queries", 0)),
            invalid=None if d.get("invalid") is None else str(d["invalid"]),
        )  # fmt: skip


def problem_checker(problem, checker=None):
    """The mesh checker that judges ``problem``: ``checker`` (default: the shared one) with the
    robot's gripper at the problem's ``gripper_opening`` where it gives one."""
    from elmp.robot.description import robot_for
    from elmp.robot.mesh_checker import mesh_checker

    robot = robot_for(problem, checker.robot if checker is not None else None)
    return checker if checker is not None and checker.robot is robot else mesh_checker(robot)


def allowed_contacts(problem) -> tuple[tuple[str, str], ...]:
    """The problem's ``allowed_contacts``: pairs of names exempt from every check (a MoveIt
    scene's allowed collision matrix)."""
    return tuple(tuple(p) for p in problem.extras.get("allowed_contacts") or ())


def check_configurations(problem, qs, checker=None) -> tuple[np.ndarray, np.ndarray, list]:
    """Mesh-check configurations (N, dof) in the problem's scene with its tool.

    Returns env (N,) bool, self (N,) bool and the per-configuration
    :class:`~elmp.robot.mesh_checker.CollisionReport` list, with obstacle indices translated to
    indices into ``problem.scene.obstacles`` (the checker itself skips padding obstacles and
    numbers the rest). Exact repeats of the previous row are checked once."""
    from elmp.robot.mesh_checker import CLOUD_OBSTACLE, CollisionReport

    checker = problem_checker(problem, checker)
    qs = as_configurations(qs, checker.robot.dof, "qs")
    keep = np.ones(len(qs), dtype=bool)
    keep[1:] = np.any(qs[1:] != qs[:-1], axis=1)
    owner = np.cumsum(keep) - 1  # row -> its distinct configuration
    reports = checker.check_many(
        qs[keep], problem.scene, problem.tool, stop_at_first=False, allowed=allowed_contacts(problem)
    )
    scene_index = [i for i, o in enumerate(problem.scene.obstacles) if not o.is_padding]
    fixed = [
        CollisionReport(
            r.env,
            r.self,
            [(b, o if o == CLOUD_OBSTACLE else scene_index[o]) for b, o in r.env_pairs],
            list(r.self_pairs),
        )  # fmt: skip
        for r in reports
    ]
    env_u = np.array([r.env for r in fixed], dtype=bool)
    self_u = np.array([r.self for r in fixed], dtype=bool)
    return env_u[owner], self_u[owner], [fixed[k] for k in owner]


#: a path must start this close to its problem's start (rad, per joint)
START_TOLERANCE_RAD = 1e-6
#: the executed spline may pass this far beyond a joint limit between waypoints (rad, 0.03°);
#: more is no valid motion (:func:`elmp.verification.verify.bounded` refines a path whose spline
#: rounds past a limit until it does not)
SPLINE_LIMIT_TOLERANCE_RAD = 5e-4
PATH_KINDS_CHECKED = ("spline", "linear")


def check_trajectory(
    problem,
    configs,
    checker=None,
    path_kind: str = "executed",
    deadline: float | None = None,
    max_queries: int | None = None,
) -> TrajectoryCollision:
    """Check the whole path of a trajectory of ``problem`` continuously (robot holding
    ``problem.tool`` in ``problem.scene``, self pairs included).

    Parameters
    ----------
    problem : elmp.types.Problem
    configs : array-like, shape (T, dof)
        The trajectory's waypoints, T >= 1, finite.
    checker : MeshCollisionChecker, optional
        Defaults to the shared :func:`elmp.robot.mesh_checker.mesh_checker`.
    path_kind : str
        ``executed`` (the default: both curves a controller may follow through the exported
        waypoints — the cubic spline the time parameterisation describes, and the polyline of a
        controller that interpolates positions linearly — each checked, free only if both are),
        ``spline`` or ``linear`` alone (:mod:`elmp.robot.joint_path`).
    deadline, max_queries
        Bounds on the check's work (``time.monotonic()`` deadline, distance queries); past
        either the verdict is not certified.

    Returns
    -------
    TrajectoryCollision
        Indices are waypoint indices: the collision lies on the path between waypoint ``i`` and
        the next (``factor`` 1); ``certified`` is False when the check ran out of budget;
        ``invalid`` says why the path is no motion of the problem (another start, beyond the
        joint limits), checked before any collision.
    """
    from elmp.robot.joint_path import JointPath
    from elmp.robot.swept import MAX_QUERIES, swept_checker

    checker = problem_checker(problem, checker)
    robot = checker.robot
    q = as_configurations(configs, robot.dof)
    kinds = PATH_KINDS_CHECKED if path_kind == "executed" else (path_kind,)
    paths = [JointPath(q, kind) for kind in kinds]
    invalid = _invalid_motion(problem, q, robot, paths)
    if invalid is not None:
        return TrajectoryCollision(env=False, self=False, first_env_index=None, first_self_index=None, n_checked=0,
                                   factor=1, method=f"continuous-{'+'.join(kinds)}", invalid=invalid)  # fmt: skip
    out = None
    for path in paths:
        rep = swept_checker(checker).check(path, problem.scene, problem.tool, deadline=deadline,
                                           max_queries=MAX_QUERIES if max_queries is None else max_queries,
                                           allowed=allowed_contacts(problem))  # fmt: skip
        col = _collision_of(rep, path, f"continuous-{'+'.join(kinds)}")
        out = col if out is None else dataclasses.replace(
            col, n_checked=col.n_checked + out.n_checked, n_queries=col.n_queries + out.n_queries)  # fmt: skip
        if not col.free:
            break
    return out


def _invalid_motion(problem, q: np.ndarray, robot, paths) -> str | None:
    off = np.abs(q[0] - np.asarray(problem.start, dtype=np.float64))
    if off.max() > START_TOLERANCE_RAD:
        j = int(np.argmax(off))
        return f"the path starts {off[j]:.3g} rad from the problem's start at joint {robot.joint_names[j]}"
    lo, hi = robot.lower, robot.upper
    bad = (q < lo - 1e-6) | (q > hi + 1e-6)
    if bad.any():
        t, j = np.argwhere(bad)[0]
        return f"waypoint {t} has joint {robot.joint_names[j]} = {q[t, j]:.4f} outside [{lo[j]:.4f}, {hi[j]:.4f}]"
    for path in (p for p in paths if p.kind == "spline"):
        low, high = path.joint_range()
        over = np.maximum(lo - low, high - hi)
        if over.max() > SPLINE_LIMIT_TOLERANCE_RAD:
            j = int(np.argmax(over))
            return (f"the executed spline passes {over[j]:.3g} rad beyond the limits of joint {robot.joint_names[j]} "
                    "between waypoints")  # fmt: skip
    return None


def _collision_of(rep, path, method: str) -> TrajectoryCollision:
    def waypoint(first):
        return None if first is None else int(path.waypoint_of_piece[first[1]]) if path.n_pieces else 0

    return TrajectoryCollision(
        env=rep.env,
        self=rep.self,
        first_env_index=waypoint(rep.env_first),
        first_self_index=waypoint(rep.self_first),
        n_checked=rep.n_configurations,
        factor=1,
        env_pairs=tuple(sorted(rep.env_pairs)),
        self_pairs=tuple(sorted(rep.self_pairs)),
        n_env_configurations=len(rep.env_pairs),
        n_self_configurations=len(rep.self_pairs),
        first_env_pair=None if rep.env_first is None else (rep.env_first[2][0], int(rep.env_first[2][1])),
        first_self_pair=None if rep.self_first is None else tuple(rep.self_first[2]),
        method=method,
        certified=rep.certified,
        first_env_s=None if rep.env_first is None else rep.env_first[0],
        first_self_s=None if rep.self_first is None else rep.self_first[0],
        n_queries=rep.n_queries,
    )
