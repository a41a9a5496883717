"""An independent audit of verified paths: pybullet's meshes, densely sampled.

The verification (:mod:`elmp.robot.swept`) proves a path free by conservative advancement on
coal's distances. This audit checks the same executed curve another way: the spline through the
waypoints rebuilt by TOPP-RA's own interpolator (``toppra.SplineInterpolator``, the curve the
time parameterisation follows), sampled so that no joint moves more than ``max_step`` (0.005 rad)
between samples, every sample's signed distances taken from pybullet
(:class:`~elmp.verification.bullet.BulletWorld`: the URDF's collision meshes, the tool's and the
scene's primitives). A sampled check can miss a contact shallower than its spacing allows, so
it cannot prove a path free; it can only find verified paths that are not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AUDIT_STEP_RAD = 0.005


@dataclass(frozen=True)
class Audit:
    """``env`` / ``self``: the most negative signed distance found (m; +inf: no contact), at path
    parameter ``env_s`` / ``self_s``; ``n`` samples."""

    env: float
    self: float
    env_s: float | None
    self_s: float | None
    n: int

    @property
    def collides(self) -> bool:
        return self.env < 0 or self.self < 0


def executed_samples(configurations, max_step: float = AUDIT_STEP_RAD, kind: str = "spline"):
    """(s, q): the executed curve (TOPP-RA's spline through the distinct waypoints at their
    chord-length parameter; ``kind="linear"``: the polyline through them) sampled with at most
    ``max_step`` per joint between samples."""
    import toppra

    from elmp.robot.joint_path import dedupe  # the executed path's own definition of a repeat

    u, _ = dedupe(np.asarray(configurations, dtype=np.float64))
    if len(u) < 2:
        return np.zeros(1), u[:1]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(u, axis=0), axis=1))])
    s /= s[-1]
    if kind == "linear":

        def spline(ss):
            return np.stack([np.interp(ss, s, u[:, j]) for j in range(u.shape[1])], axis=1)
    else:
        spline = toppra.SplineInterpolator(s, u, bc_type="clamped")
    n = 64
    while True:  # refine until the sampled steps are within the bound
        ss = np.linspace(0.0, 1.0, n)
        qs = spline(ss)
        if np.abs(np.diff(qs, axis=0)).max() <= max_step:
            return ss, qs
        n = int(n * max(2.0, 1.2 * np.abs(np.diff(qs, axis=0)).max() / max_step))


def audit_path(world, problem, configurations, max_step: float = AUDIT_STEP_RAD) -> Audit:
    """Audit one path of ``problem`` in a :class:`BulletWorld` (its scene and tool are set here)."""
    world.set_problem(problem.scene, problem.tool)
    s, qs = executed_samples(configurations, max_step)
    env, slf = world.distances(qs, margin=0.0)  # contacts only: a collision is a negative distance
    ie, is_ = int(np.argmin(env)), int(np.argmin(slf))
    return Audit(float(env[ie]), float(slf[is_]), float(s[ie]) if env[ie] < 0 else None,
                 float(s[is_]) if slf[is_] < 0 else None, len(qs))  # fmt: skip
