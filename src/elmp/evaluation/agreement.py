""":func:`agreement` labels the same configurations with the mesh checker, the sphere model
(:class:`elmp.robot.model.RobotModel`, torch), the numba sphere checker of the expert planners
(:class:`elmp.robot.sphere_checker.SphereChecker`, zero margins) and pybullet
(:class:`elmp.verification.bullet.BulletWorld`: the Panda URDF of ``pybullet_data``, obstacles and
tool primitives as pybullet primitive shapes) and counts, per pair of checkers, how often they
agree on env and on self collisions; it is what ``benchmarks/bench_checker_agreement.py`` prints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from elmp.errors import InputError
from elmp.verification.bullet import BulletWorld
from elmp.verification.collision import as_configurations, check_configurations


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
                from elmp.robot.sphere_checker import SphereChecker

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
