"""Scripted moving obstacles: a primitive whose centre follows a path at a given speed.

A :class:`MovingObstacle` is a primitive (box, cylinder or sphere; its orientation is kept) and a
motion that gives its centre as a function of simulated time ``t`` (s), vectorised over times:

- :class:`LinearMotion` — along the segment ``start → end`` at ``speed`` m/s, back and forth
  (``bounce``) or stopping at ``end``;
- :class:`CircularMotion` — around ``centre`` on a circle of ``radius`` in the plane normal to
  ``axis``, at tangential ``speed`` m/s, starting at angle ``phase`` (rad).

:func:`scene_at` is the true scene at time t (the static obstacles and the moving ones where they
are then): the camera renders it and the ground-truth collision check of the deployment loop
judges the executed path against it, waypoint by waypoint at the waypoint's time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from elmp.errors import InputError


def _vec3(v, where: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"expected 3 finite numbers, got {v!r}", where)
    return a


def _non_negative(v, where: str) -> float:
    x = float(v)
    if not math.isfinite(x) or x < 0:
        raise InputError(f"must be finite and non-negative, got {v!r}", where)
    return x


@dataclass(frozen=True)
class LinearMotion:
    """Centre moves from ``start`` to ``end`` (m, base frame) at ``speed`` (m/s); with ``bounce`` it
    then returns and repeats (a triangle wave), otherwise it stays at ``end``."""

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    speed: float
    bounce: bool = True

    def __post_init__(self):
        _vec3(self.start, "motion.start")
        _vec3(self.end, "motion.end")
        _non_negative(self.speed, "motion.speed")

    def positions(self, t) -> np.ndarray:
        """t (T,) s -> centres (T, 3) m."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        a, b = np.asarray(self.start, dtype=np.float64), np.asarray(self.end, dtype=np.float64)
        L = float(np.linalg.norm(b - a))
        if L == 0.0 or self.speed == 0.0:
            return np.broadcast_to(a, (len(t), 3)).copy()
        s = self.speed * t / L  # segment lengths travelled
        # bounce: a triangle wave, 0 at t = 0, 1 at the end after L / speed s, back to 0 after 2 L / speed s
        frac = np.abs((s + 1.0) % 2.0 - 1.0) if self.bounce else np.clip(s, 0.0, 1.0)
        return a + frac[:, None] * (b - a)


@dataclass(frozen=True)
class CircularMotion:
    """Centre moves on a circle (``centre`` m, ``radius`` m, plane normal ``axis``) at tangential
    ``speed`` (m/s), counter-clockwise about ``axis``, from angle ``phase`` (rad; 0 is along the
    plane's first axis: ``axis × z`` — or x when ``axis`` is vertical)."""

    centre: tuple[float, float, float]
    radius: float
    speed: float
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    phase: float = 0.0

    def __post_init__(self):
        _vec3(self.centre, "motion.centre")
        _non_negative(self.radius, "motion.radius")
        _non_negative(self.speed, "motion.speed")
        ax = _vec3(self.axis, "motion.axis")
        if np.linalg.norm(ax) < 1e-12:
            raise InputError("must be a non-zero vector", "motion.axis")
        if not math.isfinite(float(self.phase)):
            raise InputError(f"must be finite, got {self.phase!r}", "motion.phase")

    def _basis(self) -> tuple[np.ndarray, np.ndarray]:
        n = np.asarray(self.axis, dtype=np.float64)
        n = n / np.linalg.norm(n)
        e1 = np.cross(n, [0.0, 0.0, 1.0])
        if np.linalg.norm(e1) < 1e-9:
            e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
        e1 /= np.linalg.norm(e1)
        return e1, np.cross(n, e1)

    def positions(self, t) -> np.ndarray:
        """t (T,) s -> centres (T, 3) m."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        c = np.asarray(self.centre, dtype=np.float64)
        if self.radius == 0.0:
            return np.broadcast_to(c, (len(t), 3)).copy()
        e1, e2 = self._basis()
        ang = self.phase + self.speed * t / self.radius
        return c + self.radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)


Motion = LinearMotion | CircularMotion


@dataclass(frozen=True)
class MovingObstacle:
    """``primitive`` (its centre is ignored; its shape and orientation kept) moved by ``motion``."""

    primitive: object  # elmp.geometry.primitives.Box | Cylinder | Sphere
    motion: Motion
    name: str = "moving"

    def __post_init__(self):
        if getattr(self.primitive, "is_padding", True):
            raise InputError("a moving obstacle needs a non-empty primitive", "obstacle.primitive")

    def position(self, t: float) -> np.ndarray:
        """Centre (3,) m at time t (s)."""
        return self.motion.positions([t])[0]

    def positions(self, t) -> np.ndarray:
        """Centres (T, 3) m at times t (T,) s."""
        return self.motion.positions(t)

    def primitive_at(self, t: float):
        """The primitive at time t (same type, shape, orientation and name)."""
        from dataclasses import replace

        c = tuple(float(v) for v in self.position(t))
        name = self.primitive.name or self.name
        return replace(self.primitive, center=c, name=name)


def scene_at(scene, obstacles, t: float):
    """The true scene at time ``t``: ``scene``'s obstacles followed by every moving obstacle there.

    Obstacle index ``len(scene.obstacles) + k`` is moving obstacle k."""
    from elmp.types import Scene

    moving = tuple(m.primitive_at(t) for m in (obstacles or ()))
    return Scene(tuple(scene.obstacles) + moving, dict(scene.extras))


def crossing_sphere(
    p_start,
    p_goal,
    radius: float = 0.05,
    speed: float = 0.2,
    amplitude: float = 0.35,
    rng: np.random.Generator | None = None,
) -> MovingObstacle:
    """A sphere sweeping back and forth across the straight line between two TCP positions.

    The sphere's path is a horizontal segment of half-length ``amplitude`` (m) through the midpoint of
    ``p_start → p_goal`` (m, base frame), perpendicular to it (a random horizontal direction when the
    line is vertical), at ``speed`` m/s, starting at the far end chosen by ``rng``: it crosses the
    straight-line route of the tool about every ``2 · amplitude / speed`` s."""
    a, b = _vec3(p_start, "p_start"), _vec3(p_goal, "p_goal")
    rng = rng if rng is not None else np.random.default_rng(0)
    mid = (a + b) / 2
    d = b - a
    perp = np.cross(d, [0.0, 0.0, 1.0])
    if np.linalg.norm(perp) < 1e-6:
        ang = rng.uniform(0, 2 * np.pi)
        perp = np.array([np.cos(ang), np.sin(ang), 0.0])
    perp /= np.linalg.norm(perp)
    sign = 1.0 if rng.random() < 0.5 else -1.0
    start, end = mid + sign * amplitude * perp, mid - sign * amplitude * perp
    from elmp.geometry.primitives import Sphere

    motion = LinearMotion(tuple(start.tolist()), tuple(end.tolist()), float(speed), bounce=True)
    return MovingObstacle(Sphere(tuple(start.tolist()), (1.0, 0.0, 0.0, 0.0), float(radius), "moving_sphere"),
                          motion, "moving_sphere")  # fmt: skip
