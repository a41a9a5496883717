"""From a raw planner path to a fixed-length, smooth, limit-respecting, re-checked trajectory.

1. *Shortcutting*: random pairs (i, j) of the path are joined straight when the edge is valid
   (seeded numpy RNG, so the result depends only on the seed).
2. *Smoothing*: a cubic spline through the shortcut vertices, parametrised by chord length
   (joint space), sampled at ``n_waypoints`` uniform parameter values; where that cuts into an
   obstacle the plain polyline resampled by arc length is used instead.
3. *Time parametrisation*: one dt for the whole trajectory, the smallest for which finite
   differences of the waypoints respect the robot's velocity, acceleration and jerk limits
   (:func:`elmp.timing.uniform_dt`).
4. *Re-check*: every waypoint and every segment between consecutive waypoints (at the checker's
   motion resolution); a trajectory that fails is rejected with a reason, never returned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from elmp.timing import uniform_dt, uniform_limits_respected


@dataclass(frozen=True)
class PostprocessConfig:
    n_waypoints: int = 50
    shortcut_iters: int = 100
    limit_fraction: float = 0.9  # use at most this fraction of each limit
    min_dt: float = 0.02


class RejectedPath(Exception):
    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def shortcut(path: np.ndarray, checker, rng: np.random.Generator, iters: int) -> np.ndarray:
    """Random partial shortcutting: two random points along the polyline (by arc length, not
    only vertices) are joined straight when that edge is valid; the part between is dropped."""
    path = np.asarray(path, dtype=np.float64)
    for _ in range(iters):
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        total = cum[-1]
        if len(path) < 3 or total <= 0:
            break
        s1, s2 = np.sort(rng.uniform(0.0, total, 2))
        i = int(np.searchsorted(cum, s1, side="right") - 1)  # s1 lies on segment i
        j = int(np.searchsorted(cum, s2, side="right") - 1)
        if i == j:
            continue
        p1 = path[i] + (s1 - cum[i]) / max(seg[i], 1e-12) * (path[i + 1] - path[i])
        p2 = path[j] + (s2 - cum[j]) / max(seg[min(j, len(seg) - 1)], 1e-12) * (
            path[min(j + 1, len(path) - 1)] - path[j]
        )
        if np.linalg.norm(p2 - p1) >= s2 - s1 - 1e-9:
            continue  # no shorter
        if checker.motion_valid(p1, p2):
            path = np.concatenate([path[: i + 1], [p1, p2], path[j + 1 :]])
    # drop vertices that are (nearly) duplicates
    keep = np.concatenate([[True], np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-9])
    return path[keep]


def resample_polyline(path: np.ndarray, n: int, norm: str = "l2") -> np.ndarray:
    """n points (n,dof) equally spaced by joint-space arc length along the polyline (its vertices' hull),
    the length measured in the ``norm`` of each segment: ``"l2"`` or ``"max"`` (the largest joint's motion)."""
    path = np.asarray(path, dtype=np.float64)
    d = np.abs(np.diff(path, axis=0))
    seg = d.max(axis=1) if norm == "max" else np.linalg.norm(d, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        return np.repeat(path[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, path[:, k]) for k in range(path.shape[1])], axis=1)


def spline_resample(path: np.ndarray, n: int) -> np.ndarray:
    """Cubic spline through the vertices (chord-length parameter, natural ends), n uniform samples."""
    from scipy.interpolate import CubicSpline

    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    path = path[keep]
    if len(path) < 3:
        return resample_polyline(path, n)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    cs = CubicSpline(s, path, bc_type="natural")
    return cs(np.linspace(0.0, s[-1], n))


def postprocess(path: np.ndarray, checker, rng: np.random.Generator, cfg: PostprocessConfig = PostprocessConfig()):
    """raw path (K,dof) from start to goal -> (trajectory (n,dof), dt, used_spline: bool).

    Raises :class:`RejectedPath` with a reason when no valid fixed-length trajectory results."""
    path = np.asarray(path, dtype=np.float64)
    if not checker.path_valid(path):
        raise RejectedPath("raw_path_invalid")
    short = shortcut(path, checker, rng, cfg.shortcut_iters)
    used_spline = True
    traj = spline_resample(short, cfg.n_waypoints)
    traj[0], traj[-1] = short[0], short[-1]
    if not (checker.valid_many(traj).all() and checker.path_valid(traj)):
        used_spline = False
        traj = resample_polyline(short, cfg.n_waypoints)
        if not checker.path_valid(traj):
            # corners cut by resampling: resample densely enough to follow the polyline's vertices
            traj = _resample_keeping_vertices(short, cfg.n_waypoints)
            if traj is None or not checker.path_valid(traj):
                raise RejectedPath("resampled_path_invalid")
    dt = uniform_dt(traj, fraction=cfg.limit_fraction, min_dt=cfg.min_dt)
    if not uniform_limits_respected(traj, dt):
        raise RejectedPath("limits")
    return traj, dt, used_spline


def _resample_keeping_vertices(path: np.ndarray, n: int) -> np.ndarray | None:
    """n points that include every vertex of the polyline (so no corner is cut), the rest spread
    along the segments by length; None if the polyline has more than n vertices."""
    k = len(path)
    if k > n:
        return None
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    extra = n - k
    from elmp.robot.surface import allocate

    counts = allocate(extra, seg + 1e-12) if extra > 0 else np.zeros(k - 1, dtype=int)
    out = [path[0]]
    for i in range(k - 1):
        for t in np.linspace(0, 1, counts[i] + 2)[1:]:
            out.append(path[i] + t * (path[i + 1] - path[i]))
    return np.array(out)
