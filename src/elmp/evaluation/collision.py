"""Collision checking of whole trajectories for evaluation, and checker agreement.

The protocol (MπNets'): a trajectory's waypoints are linearly interpolated 3× in
joint space (:func:`interpolate`; 50 waypoints become 148 configurations) and *every*
configuration is checked with the mesh-based checker (:class:`elmp.robot.mesh_checker.
MeshCollisionChecker`: convex-hull link meshes + the problem's exact tool primitives against
the scene's exact primitives), which is independent of the sphere model the planners optimise
against. :func:`check_trajectory` reports env and self collisions separately, where along the
trajectory they first happen and which bodies and obstacles were involved (tool included).

:func:`agreement` labels the same configurations with the mesh checker, the sphere model
(:class:`elmp.robot.model.RobotModel`, torch), the numba sphere checker of the expert planners
(:class:`elmp.experts.checker.SphereChecker`, zero margins) and pybullet (:class:`BulletWorld`:
the Panda URDF of ``pybullet_data``, obstacles and tool primitives as pybullet primitive shapes)
and counts, per pair of checkers, how often they agree on env and on self collisions; it is what
``benchmarks/bench_checker_agreement.py`` prints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from elmp.errors import InputError
from elmp.protocol import INTERPOLATION_FACTOR  # noqa: F401 (re-exported): every path is checked after it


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
    """Mesh-checker verdict on one interpolated trajectory.

    Indices are into the interpolated sequence (``factor * (T - 1) + 1`` configurations):
    configuration ``i`` lies ``i / factor`` of the way along the waypoints, so it is between
    waypoints ``i // factor`` and ``i // factor + 1``. Bodies are link names or ``tool[j]``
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

    @property
    def free(self) -> bool:
        return not (self.env or self.self)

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
        )  # fmt: skip


def check_configurations(problem, qs, checker=None) -> tuple[np.ndarray, np.ndarray, list]:
    """Mesh-check configurations (N, dof) in the problem's scene with its tool.

    Returns env (N,) bool, self (N,) bool and the per-configuration
    :class:`~elmp.robot.mesh_checker.CollisionReport` list, with obstacle indices translated to
    indices into ``problem.scene.obstacles`` (the checker itself skips padding obstacles and
    numbers the rest). Exact repeats of the previous row are checked once."""
    from elmp.robot.mesh_checker import CLOUD_OBSTACLE, CollisionReport, mesh_checker

    checker = checker or mesh_checker()
    qs = as_configurations(qs, checker.robot.dof, "qs")
    keep = np.ones(len(qs), dtype=bool)
    keep[1:] = np.any(qs[1:] != qs[:-1], axis=1)
    owner = np.cumsum(keep) - 1  # row -> its distinct configuration
    reports = checker.check_many(qs[keep], problem.scene, problem.tool, stop_at_first=False)
    scene_index = [i for i, o in enumerate(problem.scene.obstacles) if not o.is_padding]
    fixed = [
        CollisionReport(r.env, r.self, [(b, o if o == CLOUD_OBSTACLE else scene_index[o]) for b, o in r.env_pairs],
                        list(r.self_pairs))  # fmt: skip
        for r in reports
    ]
    env_u = np.array([r.env for r in fixed], dtype=bool)
    self_u = np.array([r.self for r in fixed], dtype=bool)
    return env_u[owner], self_u[owner], [fixed[k] for k in owner]


def check_trajectory(problem, configs, checker=None, factor: int = INTERPOLATION_FACTOR) -> TrajectoryCollision:
    """Check a trajectory of ``problem`` (robot holding ``problem.tool`` in ``problem.scene``).

    Parameters
    ----------
    problem : elmp.types.Problem
    configs : array-like, shape (T, dof)
        The trajectory's waypoints, T >= 1, finite.
    checker : MeshCollisionChecker, optional
        Defaults to the shared :func:`elmp.robot.mesh_checker.mesh_checker`.
    factor : int
        Interpolation factor (the protocol uses 3).

    Returns
    -------
    TrajectoryCollision
        Over all ``factor * (T - 1) + 1`` interpolated configurations, checked as one batch.
    """
    from elmp.robot.mesh_checker import mesh_checker

    checker = checker or mesh_checker()
    q = as_configurations(configs, checker.robot.dof)
    qi = interpolate(q, factor)
    env, slf, reports = check_configurations(problem, qi, checker)
    env_pairs = sorted({p for r in reports for p in r.env_pairs})
    self_pairs = sorted({tuple(p) for r in reports for p in r.self_pairs})
    i_env = int(np.argmax(env)) if env.any() else None
    i_self = int(np.argmax(slf)) if slf.any() else None
    return TrajectoryCollision(
        env=bool(env.any()),
        self=bool(slf.any()),
        first_env_index=int(np.argmax(env)) if env.any() else None,
        first_self_index=int(np.argmax(slf)) if slf.any() else None,
        n_checked=len(qi),
        factor=_as_factor(factor),
        env_pairs=tuple(env_pairs),
        self_pairs=tuple(self_pairs),
        n_env_configurations=int(env.sum()),
        n_self_configurations=int(slf.sum()),
        first_env_pair=tuple(reports[i_env].env_pairs[0]) if i_env is not None and reports[i_env].env_pairs else None,
        first_self_pair=tuple(reports[i_self].self_pairs[0]) if i_self is not None and reports[i_self].self_pairs
        else None,
    )  # fmt: skip


# --------------------------------------------------------------------------- pybullet
class BulletWorld:
    """A pybullet DIRECT world with the robot's URDF, for cross-checking the mesh checker.

    Obstacles and tool primitives are pybullet primitive shapes (box, cylinder, sphere) at their
    exact poses; links are the URDF's collision meshes (pybullet uses their convex hulls). Self
    collision uses the mesh checker's pair list (so that pair *policy* does not show up as a
    geometric disagreement): its link pairs, and every tool primitive against the links the tool
    may not touch. Non-actuated joints (the fingers) are held at the description's values. The
    fixed base (``static_links``) is left out of env distances, as in the mesh checker.
    """

    def __init__(self, robot=None, self_pairs=None, tool_links=None):
        import pybullet as pb

        from elmp.robot.description import FIXED, default_robot
        from elmp.robot.mesh_checker import mesh_checker

        self.pb = pb
        self.robot = robot or default_robot()
        self.cid = pb.connect(pb.DIRECT)
        self.body = pb.loadURDF(self.robot.urdf_path, useFixedBase=True, physicsClientId=self.cid)
        base = pb.getBodyInfo(self.body, physicsClientId=self.cid)[0].decode()
        child = {}  # link name -> pybullet joint (= link) index
        joint = {}  # joint name -> index
        for j in range(pb.getNumJoints(self.body, physicsClientId=self.cid)):
            info = pb.getJointInfo(self.body, j, physicsClientId=self.cid)
            joint[info[1].decode()] = j
            child[info[12].decode()] = j
        child[base] = -1
        self._child = child
        missing = [n for n in self.robot.joint_names if n not in joint]
        if missing:
            raise InputError(f"joints {missing} are not in the URDF {self.robot.urdf_path}", "robot.joint_names")
        self.q_joints = [joint[n] for n in self.robot.joint_names]
        self.held = [
            (child[name], float(v))
            for name, jt, ji, v in zip(
                self.robot.frame_names, self.robot.joint_type, self.robot.joint_index, self.robot.fixed_value
            )
            if jt != FIXED and ji < 0 and name in child
        ]
        if self_pairs is None or tool_links is None:
            mc = mesh_checker(self.robot)
            self_pairs = [(mc.links[a], mc.links[b]) for a, b in mc.self_pairs] if self_pairs is None else self_pairs
            tool_links = [mc.links[i] for i in mc.tool_links] if tool_links is None else tool_links
        self.self_pairs = [(child[a], child[b]) for a, b in self_pairs]
        self.tool_links = [child[n] for n in tool_links]
        # the fixed base is left out of env checks, as in the other checkers
        self.static_links = frozenset(child[n] for n in self.robot.static_links if n in child)
        self.obstacle_bodies: list[int] = []
        self.tool_bodies: list[int] = []
        self.tool_T = np.zeros((0, 4, 4))
        self._kin = None

    def close(self) -> None:
        if self.cid is not None:
            self.pb.disconnect(self.cid)
            self.cid = None

    def __enter__(self) -> BulletWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _shape(self, prim) -> int:
        pb = self.pb
        if prim.type == "box":
            return pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(prim.half_extents), physicsClientId=self.cid)
        if prim.type == "cylinder":
            return pb.createCollisionShape(
                pb.GEOM_CYLINDER, radius=prim.radius, height=prim.height, physicsClientId=self.cid
            )
        if prim.type == "sphere":
            return pb.createCollisionShape(pb.GEOM_SPHERE, radius=prim.radius, physicsClientId=self.cid)
        raise TypeError(type(prim))

    def _body(self, prim, T=None) -> int:
        from elmp.geometry.transforms import matrix_to_pose_np

        p, (w, x, y, z) = matrix_to_pose_np(prim.T if T is None else T)
        return self.pb.createMultiBody(
            0, self._shape(prim), basePosition=p.tolist(), baseOrientation=[x, y, z, w], physicsClientId=self.cid
        )

    def set_problem(self, scene, tool=None) -> None:
        """Replace the obstacles and the held tool."""
        for b in self.obstacle_bodies + self.tool_bodies:
            self.pb.removeBody(b, physicsClientId=self.cid)
        obstacles = [o for o in (scene.obstacles if scene is not None else ()) if not o.is_padding]
        self.obstacle_bodies = [self._body(o) for o in obstacles]
        prims = list(tool.primitives) if tool is not None else []
        self.tool_bodies = [self._body(p) for p in prims]
        self.tool_T = np.array([p.T for p in prims]).reshape(-1, 4, 4)

    def _min_distance(self, margin: float, skip_links_a=frozenset(), **kw) -> float:
        pts = self.pb.getClosestPoints(distance=margin, physicsClientId=self.cid, **kw)
        return min((c[8] for c in pts if c[3] not in skip_links_a), default=np.inf)

    def tcp_poses(self, qs: np.ndarray) -> np.ndarray:
        """(N,dof) -> TCP poses (N,4,4) by our FK (float64)."""
        import torch

        from elmp.robot.kinematics import Kinematics

        if self._kin is None:
            self._kin = Kinematics(self.robot, torch.float64)
        with torch.no_grad():
            return self._kin(torch.as_tensor(qs))[:, self.robot.frame_index(self.robot.tcp)].numpy()

    def set_configuration(self, q, T_tcp: np.ndarray | None = None) -> None:
        """Pose the arm at q (dof,) rad, the held joints (fingers) at their values and the tool
        bodies at the TCP pose ``T_tcp`` (4,4; default FK(q))."""
        from elmp.geometry.transforms import matrix_to_pose_np

        pb, cid = self.pb, self.cid
        for j, v in zip(self.q_joints, q):
            pb.resetJointState(self.body, j, float(v), physicsClientId=cid)
        for j, v in self.held:
            pb.resetJointState(self.body, j, v, physicsClientId=cid)
        if self.tool_bodies:
            T = self.tcp_poses(np.asarray(q, dtype=np.float64)[None])[0] if T_tcp is None else T_tcp
            for b, Tp in zip(self.tool_bodies, self.tool_T):
                p, (w, x, y, z) = matrix_to_pose_np(T @ Tp)
                pb.resetBasePositionAndOrientation(b, p.tolist(), [x, y, z, w], physicsClientId=cid)

    def distances(self, qs, margin: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances (N,), (N,) of the closest env and self contact at each configuration.

        Only contacts closer than ``margin`` are found; +inf where there is none. Collision is a
        negative distance."""
        qs = as_configurations(qs, self.robot.dof, "qs")
        T_tcp = self.tcp_poses(qs)
        env = np.full(len(qs), np.inf)
        slf = np.full(len(qs), np.inf)
        for k, q in enumerate(qs):
            self.set_configuration(q, T_tcp[k])
            e = np.inf
            for ob in self.obstacle_bodies:
                e = min(e, self._min_distance(margin, self.static_links, bodyA=self.body, bodyB=ob))
                for a in self.tool_bodies:
                    e = min(e, self._min_distance(margin, bodyA=a, bodyB=ob))
            s = np.inf
            for la, lb in self.self_pairs:
                s = min(s, self._min_distance(margin, bodyA=self.body, bodyB=self.body, linkIndexA=la, linkIndexB=lb))
            for tb in self.tool_bodies:
                for lk in self.tool_links:
                    s = min(s, self._min_distance(margin, bodyA=tb, bodyB=self.body, linkIndexB=lk))
            env[k], slf[k] = e, s
        return env, slf


# --------------------------------------------------------------------------- agreement
@dataclass(frozen=True)
class Confusion:
    """Counts of (reference, other) verdicts on the same configurations: ``free_hit`` is the
    number where the reference says free and the other checker says collision."""

    free_free: int
    free_hit: int
    hit_free: int
    hit_hit: int

    @staticmethod
    def of(reference: np.ndarray, other: np.ndarray) -> Confusion:
        r, o = np.asarray(reference, dtype=bool), np.asarray(other, dtype=bool)
        return Confusion(int(np.sum(~r & ~o)), int(np.sum(~r & o)), int(np.sum(r & ~o)), int(np.sum(r & o)))

    @property
    def n(self) -> int:
        return self.free_free + self.free_hit + self.hit_free + self.hit_hit

    @property
    def agreement(self) -> float:
        return (self.free_free + self.hit_hit) / self.n if self.n else float("nan")

    @property
    def missed(self) -> float:
        """Fraction of the reference's collisions the other checker calls free."""
        k = self.hit_free + self.hit_hit
        return self.hit_free / k if k else float("nan")

    @property
    def false_alarm(self) -> float:
        """Fraction of the reference's free configurations the other checker calls colliding."""
        k = self.free_free + self.free_hit
        return self.free_hit / k if k else float("nan")

    def to_dict(self) -> dict:
        return {
            "free_free": self.free_free,
            "free_hit": self.free_hit,
            "hit_free": self.hit_free,
            "hit_hit": self.hit_hit,
            "agreement": self.agreement,
        }


@dataclass
class AgreementReport:
    """Labels of every checker on the same N configurations.

    ``env[name]`` / ``self_[name]`` are (N,) bool collision labels, ``seconds[name]`` the query time
    (scene set-up and JIT compilation excluded), ``family`` (N,) the env family of each
    configuration's problem; ``bullet_env`` / ``bullet_self`` (N,) pybullet's signed distances
    (+inf beyond its query margin), to tell borderline disagreements from real ones."""

    n: int
    family: np.ndarray
    env: dict[str, np.ndarray] = field(default_factory=dict)
    self_: dict[str, np.ndarray] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    bullet_env: np.ndarray | None = None
    bullet_self: np.ndarray | None = None

    @property
    def checkers(self) -> tuple[str, ...]:
        return tuple(self.env)

    def confusion(self, other: str, kind: str = "env", reference: str = "mesh", mask=None) -> Confusion:
        """Confusion of ``other`` against ``reference`` for ``kind`` in {"env", "self", "any"}."""
        if kind == "env":
            r, o = self.env[reference], self.env[other]
        elif kind == "self":
            r, o = self.self_[reference], self.self_[other]
        elif kind == "any":
            r, o = self.env[reference] | self.self_[reference], self.env[other] | self.self_[other]
        else:
            raise InputError(f"expected 'env', 'self' or 'any', got {kind!r}", "kind")
        if mask is not None:
            r, o = r[mask], o[mask]
        return Confusion.of(r, o)

    def states_per_second(self, name: str) -> float:
        return self.n / self.seconds[name] if self.seconds.get(name) else float("inf")


def agreement(
    problems,
    states,
    checker=None,
    model=None,
    bullet: bool = True,
    numba: bool = True,
    bullet_margin: float = 0.002,
    progress=None,
) -> AgreementReport:
    """Label configurations of sampled problems with every checker and keep the verdicts.

    Parameters
    ----------
    problems : sequence of Problem, length P
    states : sequence of array-like, length P, each (N_i, dof)
        Configurations to check in problem i's scene with its tool.
    checker : MeshCollisionChecker, optional
        The reference (default: the shared instance).
    model : RobotModel, optional
        Sphere model (default float64 on the CPU); env collision where any robot or tool sphere
        has scene distance <= 0, self collision where any checked sphere pair overlaps: the two
        halves of ``RobotModel.collision_free`` at zero margins.
    bullet, numba : bool
        Also label with pybullet (:class:`BulletWorld`) / the numba SphereChecker (zero margins).
    bullet_margin : float
        pybullet's closest-point query distance (only reported, not used for the labels).
    progress : callable(int), optional
        Called with the number of problems done.

    Returns
    -------
    AgreementReport
        Checkers named ``mesh``, ``sphere`` and, if asked, ``numba`` and ``bullet``.
    """
    import torch

    from elmp.geometry.sdf import pack_scenes
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.robot.model import RobotModel, pack_tool_spheres

    problems = list(problems)
    states = list(states)
    if len(problems) != len(states):
        raise InputError(f"expected one state array per problem, got {len(states)} for {len(problems)}", "states")
    checker = checker or mesh_checker()
    model = model or RobotModel(checker.robot, torch.float64)
    dof = checker.robot.dof
    qs = [as_configurations(s, dof, f"states[{i}]") for i, s in enumerate(states)]
    N = sum(len(q) for q in qs)
    names = ["mesh", "sphere"] + (["numba"] if numba else []) + (["bullet"] if bullet else [])
    env = {k: np.zeros(N, dtype=bool) for k in names}
    slf = {k: np.zeros(N, dtype=bool) for k in names}
    sec = dict.fromkeys(names, 0.0)
    family = np.empty(N, dtype=object)
    b_env = np.full(N, np.inf) if bullet else None
    b_self = np.full(N, np.inf) if bullet else None
    world = BulletWorld(checker.robot) if bullet else None
    try:
        at = 0
        for i, (p, q) in enumerate(zip(problems, qs)):
            sl = slice(at, at + len(q))
            at += len(q)
            family[sl] = p.env
            t0 = time.perf_counter()
            e, s, _ = check_configurations(p, q, checker)
            sec["mesh"] += time.perf_counter() - t0
            env["mesh"][sl], slf["mesh"][sl] = e, s

            packed = pack_scenes([p.scene]).to(model.dtype)
            ts = None if p.tool is None else pack_tool_spheres([p.tool], model.dtype)
            t0 = time.perf_counter()
            with torch.no_grad():
                n = len(q)
                tsn = None if ts is None else ts.expand(n, -1, -1)
                f = model.frames(torch.as_tensor(q, dtype=model.dtype))
                ed = model.env_distance(f, packed.index(torch.zeros(n, dtype=torch.long)), tsn)
                sd = model.self_distance(f, tsn)
            sec["sphere"] += time.perf_counter() - t0
            env["sphere"][sl] = (ed.amin(1) <= 0).numpy()
            slf["sphere"][sl] = (sd.amin(1) <= 0).numpy()

            if numba:
                from elmp.experts.checker import SphereChecker

                sc = SphereChecker(p.scene, p.tool, checker.robot, env_margin=0.0, self_margin=0.0)
                sc.clearances(q[0])  # compiled once per process; keep it out of the timing
                t0 = time.perf_counter()
                cl = np.array([sc.clearances(x) for x in q]).reshape(-1, 2)
                sec["numba"] += time.perf_counter() - t0
                env["numba"][sl], slf["numba"][sl] = cl[:, 0] <= 0, cl[:, 1] <= 0

            if bullet:
                world.set_problem(p.scene, p.tool)
                t0 = time.perf_counter()
                de, ds = world.distances(q, bullet_margin)
                sec["bullet"] += time.perf_counter() - t0
                b_env[sl], b_self[sl] = de, ds
                env["bullet"][sl], slf["bullet"][sl] = de < 0, ds < 0
            if progress is not None:
                progress(i + 1)
    finally:
        if world is not None:
            world.close()
    return AgreementReport(N, family, env, slf, sec, b_env, b_self)
