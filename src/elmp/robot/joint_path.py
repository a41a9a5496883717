"""A joint-space path ``q(s)``, ``s`` in [0, 1], as the controller executes it.

The geometric path a trajectory follows is the one its time parameterisation is computed on
(:mod:`elmp.timing`): the clamped cubic spline through the waypoints (exact repeats dropped) at
their normalised chord-length parameter — TOPP-RA times that curve, so a controller following
the timed samples sweeps it. ``kind="linear"`` is the polyline through the same waypoints.

Both are piecewise cubic polynomials, one piece per pair of consecutive distinct waypoints.
:meth:`JointPath.variation` gives, for any sub-interval of a piece, each joint's exact total
variation (the sum of its monotone excursions), which is what a conservative motion bound needs:
a point of a link driven by joint ``j`` moves at most ``reach_j × variation_j`` while the path
sweeps that interval (:mod:`elmp.robot.swept`).
"""

from __future__ import annotations

import numpy as np

from elmp.errors import InputError

PATH_KINDS = ("spline", "linear")


def dedupe(q: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints without exact repeats (largest joint difference to the last kept waypoint <=
    ``tol``: a run of tiny steps cannot drift away unseen) and, for every original waypoint, the
    index of the kept one it equals."""
    q = np.asarray(q, dtype=np.float64)
    if len(q) == 0:
        return q, np.zeros(0, dtype=int)
    step = np.abs(np.diff(q, axis=0)).max(axis=1) if len(q) > 1 else np.zeros(0)
    if (step > tol).all():  # the common case: no repeats
        return q, np.arange(len(q))
    keep = [0]
    owner = np.zeros(len(q), dtype=int)
    for i in range(1, len(q)):
        if np.abs(q[i] - q[keep[-1]]).max() > tol:
            keep.append(i)
        owner[i] = len(keep) - 1
    return q[keep], owner


def chord_parameter(u: np.ndarray) -> np.ndarray:
    """Normalised cumulative chord length of distinct waypoints ``u`` (K >= 2): 0 … 1."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(u, axis=0), axis=1))])
    return s / s[-1]


class JointPath:
    """``q(s)`` through waypoints (T, dof): pieces ``[knots[i], knots[i+1]]``, on piece ``i``
    ``q(s) = Σ_k coeffs[k, i] (s − knots[i])^(3−k)`` (scipy's ``PPoly`` layout).

    ``waypoint_of_piece[i]`` is the original waypoint index at which piece ``i`` starts (the last
    of any exact repeats). A path of one distinct configuration has no pieces; ``point`` is it."""

    def __init__(self, configurations, kind: str = "spline"):
        if kind not in PATH_KINDS:
            raise InputError(f"expected one of {PATH_KINDS}, got {kind!r}", "path_kind")
        q = np.asarray(configurations, dtype=np.float64)
        if q.ndim != 2 or len(q) == 0 or not np.isfinite(q).all():
            raise InputError(f"expected a finite (T, dof) array, T >= 1, got shape {q.shape}", "configurations")
        self.kind = kind
        self.configurations = q
        u, owner = dedupe(q)
        self.distinct = u
        self.point = u[0]
        self.dof = q.shape[1]
        if len(u) < 2:
            self.knots = np.zeros(1)
            self.coeffs = np.zeros((4, 0, self.dof))
            self.waypoint_of_piece = np.zeros(0, dtype=int)
            return
        s = chord_parameter(u)
        if kind == "spline":
            from scipy.interpolate import CubicSpline

            cs = CubicSpline(s, u, bc_type="clamped")
            coeffs = np.asarray(cs.c, dtype=np.float64)
        else:
            h = np.diff(s)
            coeffs = np.zeros((4, len(u) - 1, self.dof))
            coeffs[2] = np.diff(u, axis=0) / h[:, None]
            coeffs[3] = u[:-1]
        self.knots = s
        self.coeffs = coeffs
        self.waypoint_of_piece = np.searchsorted(owner, np.arange(len(u) - 1), side="right") - 1

    @property
    def n_pieces(self) -> int:
        return self.coeffs.shape[1]

    def _local(self, piece, s) -> tuple[np.ndarray, np.ndarray]:
        piece = np.asarray(piece, dtype=int)
        return self.coeffs[:, piece], np.asarray(s, dtype=np.float64) - self.knots[piece]

    def evaluate(self, piece, s) -> np.ndarray:
        """q at parameters ``s`` (n,) on pieces ``piece`` (n,) -> (n, dof)."""
        c, t = self._local(piece, s)
        t = t[:, None]
        return ((c[0] * t + c[1]) * t + c[2]) * t + c[3]

    def __call__(self, s) -> np.ndarray:
        """q at global parameters ``s`` (n,) in [0, 1] -> (n, dof)."""
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=np.float64)), 0.0, 1.0)
        if self.n_pieces == 0:
            return np.repeat(self.point[None], len(s), axis=0)
        piece = np.clip(np.searchsorted(self.knots, s, side="right") - 1, 0, self.n_pieces - 1)
        return self.evaluate(piece, s)

    def _critical_values(self, piece, a, b) -> np.ndarray:
        """q at ``a``, at the roots of q' inside ``(a, b)`` and at ``b`` on each piece, in order
        -> (4, n, dof) (a root outside the interval stands in as ``a``)."""
        piece = np.asarray(piece, dtype=int)
        c = self.coeffs[:, piece]  # (4, n, dof)
        ta = (np.asarray(a, dtype=np.float64) - self.knots[piece])[:, None] * np.ones(self.dof)
        tb = (np.asarray(b, dtype=np.float64) - self.knots[piece])[:, None] * np.ones(self.dof)
        # roots of q'(t) = 3 c0 t² + 2 c1 t + c2 inside (ta, tb), by the numerically stable form
        # (no cancellation when |A| << |B|): q = -(B + sign(B) sqrt(disc)) / 2, r1 = q / A,
        # r2 = C / q; a vanishing A leaves the linear root -C / B (r2's limit)
        A, B, C = 3 * c[0], 2 * c[1], c[2]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            disc = B * B - 4 * A * C
            sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
            qq = -0.5 * (B + np.where(B >= 0, 1.0, -1.0) * sq)
            r1 = np.where(A != 0, qq / A, np.nan)
            r2 = np.where(qq != 0, C / qq, np.where(A != 0, 0.0, np.nan))
        pts = [ta]
        for r in (r1, r2):
            inside = (r > ta) & (r < tb)
            pts.append(np.where(inside, r, ta))
        pts.append(tb)
        tt = np.sort(np.stack(pts), axis=0)  # (4, n, dof)
        return ((c[0] * tt + c[1]) * tt + c[2]) * tt + c[3]

    def variation(self, piece, a, b) -> np.ndarray:
        """Each joint's total variation over ``[a_n, b_n]`` within piece ``piece_n`` -> (n, dof):
        ``|q(b) − q(a)|`` plus the back-and-forth at the derivative's roots inside the interval."""
        return np.abs(np.diff(self._critical_values(piece, a, b), axis=0)).sum(axis=0)

    def joint_range(self) -> tuple[np.ndarray, np.ndarray]:
        """The exact (lowest, highest) value of each joint over the whole path (a spline may pass
        a little beyond its waypoints) -> (dof,), (dof,)."""
        if self.n_pieces == 0:
            return self.point.copy(), self.point.copy()
        i = np.arange(self.n_pieces)
        v = self._critical_values(i, self.knots[:-1], self.knots[1:])
        return v.min(axis=(0, 1)), v.max(axis=(0, 1))


def bound_steps(configurations, max_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints (T, dof) with linear points inserted so that no joint moves more than
    ``max_step`` between consecutive ones -> (configurations, index of each original waypoint).
    Segments already within the bound are kept exactly; the originals appear unchanged."""
    q = np.asarray(configurations, dtype=np.float64)
    if not (np.isfinite(max_step) and max_step > 0):
        raise InputError(f"must be a positive number of radians, got {max_step!r}", "max_joint_step")
    if len(q) < 2:
        return q.copy(), np.arange(len(q))
    steps = np.abs(np.diff(q, axis=0)).max(axis=1)
    n = np.maximum(1, np.ceil(steps / max_step - 1e-12)).astype(int)  # sub-segments per segment
    if (n == 1).all():
        return q.copy(), np.arange(len(q))
    rows = [q[:1]]
    for i, k in enumerate(n):
        f = (np.arange(1, k + 1) / k)[:, None]
        seg = q[i] + f * (q[i + 1] - q[i])
        seg[-1] = q[i + 1]
        rows.append(seg)
    index = np.concatenate([[0], np.cumsum(n)])
    return np.concatenate(rows), index
