"""The planning collision checker: robot + tool spheres against one scene, compiled with numba.

The planners call it per state and per edge, so it must cost microseconds, not the ≈1 ms of a
torch call. It evaluates exactly the sphere model of :class:`elmp.robot.model.RobotModel` (same
FK, same spheres, same SDF formulas, same self-collision pairs, tool included) for one
configuration at a time, with a bounding-sphere reject before each primitive's SDF and an early
exit at the first violation.

Validity: every sphere clears the scene by ``env_margin`` and every self pair by ``self_margin``.
The spheres of the fixed base (:attr:`~elmp.robot.description.RobotDescription.static_links`,
``panda_link0``) are left out of the env check, as in :meth:`elmp.robot.model.RobotModel.
env_distance`: the base cannot move, so its contact with the scene -- typically the stand or table
it is mounted on, e.g. robometrics' ``cube_robot_stand`` -- is not something a motion causes or
avoids. They still count for self-collision (the tool or hand hitting the base is a collision).

Motion resolution: ``D = Σ_j r_j |Δq_j|`` bounds how far any sphere centre moves along an edge
q1→q2 (r_j: the largest distance of a sphere centre from joint j along the chain). Edges are
checked by conservative advancement: from a state with env clearance e the next checked state is
(e − (1−f)·m)/D further, never closer than the fixed resolution f·m/D, and no further than any
self pair could close (per pair, only the joints between its two links count). So between two
checked states no sphere moves more than its clearance minus (1−f)·m: with the default f = ½
every sphere keeps ≥ ½ of the margin everywhere on an accepted edge (tested against dense
sampling). In free space this takes ~10× fewer states than the fixed resolution, which remains
available as ``_motion_valid_fixed`` for reference.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from elmp.geometry.compiled import _NJ, _box_dist, _cyl_dist, cloud_min
from elmp.geometry.compiled import scene_arrays as _scene_arrays
from elmp.robot.compiled import _centres, _fk
from elmp.robot.compiled import kin_arrays as _kin_arrays
from elmp.robot.description import RobotDescription, default_robot
from elmp.robot.spheres import SphereModel, sphere_model


@_NJ
def _env_min(c, rad, box_R, box_c, box_h, box_b, cyl_R, cyl_c, cyl_rh, cyl_b, sph_c, sph_r, stop_below):
    """min over spheres of (scene distance − radius); returns early once below stop_below."""
    best = 1e9
    for m in range(c.shape[0]):
        x, y, z, r = c[m, 0], c[m, 1], c[m, 2], rad[m]
        for j in range(box_c.shape[0]):
            dx, dy, dz = x - box_c[j, 0], y - box_c[j, 1], z - box_c[j, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) - box_b[j] - r >= best:
                continue
            d = _box_dist(j, dx, dy, dz, box_R, box_h) - r
            if d < best:
                best = d
                if best < stop_below:
                    return best
        for j in range(cyl_c.shape[0]):
            dx, dy, dz = x - cyl_c[j, 0], y - cyl_c[j, 1], z - cyl_c[j, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) - cyl_b[j] - r >= best:
                continue
            d = _cyl_dist(j, dx, dy, dz, cyl_R, cyl_rh) - r
            if d < best:
                best = d
                if best < stop_below:
                    return best
        for j in range(sph_c.shape[0]):
            dx, dy, dz = x - sph_c[j, 0], y - sph_c[j, 1], z - sph_c[j, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz) - sph_r[j] - r
            if d < best:
                best = d
                if best < stop_below:
                    return best
    return best


@_NJ
def _scene_min(c, rad, scene, stop_below):
    """_env_min over a scene tuple of _scene_arrays: its primitives, then its cloud."""
    e = _env_min(
        c,
        rad,
        scene[0],
        scene[1],
        scene[2],
        scene[3],
        scene[4],
        scene[5],
        scene[6],
        scene[7],
        scene[8],
        scene[9],
        stop_below,
    )
    if e < stop_below or scene[14].shape[0] == 0:
        return e
    return min(e, cloud_min(c, rad, scene[10], scene[11], scene[12], scene[13], scene[14], scene[15], scene[16],
                            stop_below))  # fmt: skip


@_NJ
def _group_gap(frames, grp, g):
    """Lower bound on every pair distance of pair group g: the distance of the bounding spheres
    of its two bodies (grp = (start, frame_a, frame_b, centre_a, radius_a, centre_b, radius_b))."""
    A = frames[grp[1][g]]
    B = frames[grp[2][g]]
    ca, cb = grp[3][g], grp[5][g]
    d2 = 0.0
    for r in range(3):
        xa = A[r, 0] * ca[0] + A[r, 1] * ca[1] + A[r, 2] * ca[2] + A[r, 3]
        xb = B[r, 0] * cb[0] + B[r, 1] * cb[1] + B[r, 2] * cb[2] + B[r, 3]
        d2 += (xa - xb) * (xa - xb)
    return math.sqrt(d2) - grp[4][g] - grp[6][g]


@_NJ
def _self_min_grouped(frames, c, pairs, pair_r, grp, stop_below):
    """Exact min pair distance (early exit below stop_below), skipping every pair group whose
    bounding spheres are already farther apart than the best pair found so far."""
    best = 1e9
    start = grp[0]
    for g in range(start.shape[0] - 1):
        if _group_gap(frames, grp, g) >= best:
            continue
        for p in range(start[g], start[g + 1]):
            a, b = pairs[p, 0], pairs[p, 1]
            dx, dy, dz = c[a, 0] - c[b, 0], c[a, 1] - c[b, 1], c[a, 2] - c[b, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz) - pair_r[p]
            if d < best:
                best = d
                if best < stop_below:
                    return best
    return best


@_NJ
def _self_step_grouped(frames, c, pairs, pair_r, grp, Dp, Dg, self_margin):
    """_self_step with a group bound: a group whose bounding spheres are > self_margin apart
    and cannot close within the current step (gap/Dg, Dg its largest Dp) is skipped. The
    returned distance is exact when below self_margin (it only decides validity)."""
    best = 1e9
    step = 1e9
    start = grp[0]
    for g in range(start.shape[0] - 1):
        gap = _group_gap(frames, grp, g)
        if gap > self_margin and (Dg[g] <= 0.0 or (gap - self_margin) / Dg[g] >= step):
            if gap < best:
                best = gap
            continue
        for p in range(start[g], start[g + 1]):
            a, b = pairs[p, 0], pairs[p, 1]
            dx, dy, dz = c[a, 0] - c[b, 0], c[a, 1] - c[b, 1], c[a, 2] - c[b, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz) - pair_r[p]
            if d < best:
                best = d
            if Dp[p] > 0.0:
                st = (d - self_margin) / Dp[p]
                if st < step:
                    step = st
    return best, step


@_NJ
def _valid(q, kin, sph, scene, env_margin, self_margin):
    frames = _fk(q, kin[0], kin[1], kin[2], kin[3], kin[4])
    c = _centres(frames, sph[0], sph[1])
    if _self_min_grouped(frames, c, sph[3], sph[4], sph[5], self_margin) <= self_margin:
        return False
    e = _scene_min(c[sph[6] :], sph[2][sph[6] :], scene, env_margin)
    return e > env_margin


@_NJ
def _valid_many(qs, kin, sph, scene, env_margin, self_margin):
    out = np.empty(qs.shape[0], dtype=np.bool_)
    for i in range(qs.shape[0]):
        out[i] = _valid(qs[i], kin, sph, scene, env_margin, self_margin)
    return out


#: the smallest margin the motion check's resolution is derived from (m): see _motion_valid
MIN_RESOLUTION_MARGIN = 1e-3


@_NJ
def _motion_valid(q1, q2, reach, pair_reach, kin, sph, scene, env_margin, self_margin, fraction):
    """Conservative advancement along q1 → q2 (q1 itself is valid by contract).

    D = Σ_j reach_j |Δq_j| bounds how far any sphere centre moves over the whole edge, and
    Dp = pair_reach_p · |Δq| how much pair p's distance can change (only the joints between
    the two links count). At a checked state with env clearance e (> m, else invalid) and pair
    distances s_p (> self_margin), the next state is min(max(e − (1−f)m, f m)/D,
    min_p (s_p − self_margin)/Dp) further along (the env term never below f·m/D). Between checks
    every sphere therefore keeps ≥ (1−f)·m of clearance and no self pair closes past
    self_margin; near obstacles the steps shrink to the fixed resolution f·m/D."""
    dq = q2 - q1
    adq = np.abs(dq)
    D = 0.0
    for j in range(dq.shape[0]):
        D += reach[j] * adq[j]
    if D <= 0.0:
        return True
    Dp = pair_reach @ adq
    start = sph[5][0]
    Dg = np.zeros(start.shape[0] - 1)
    for g in range(start.shape[0] - 1):
        for p in range(start[g], start[g + 1]):
            if Dp[p] > Dg[g]:
                Dg[g] = Dp[p]
    # the fixed resolution f·m/D; a margin below 1 mm (0 for near-contact planning) would let the
    # steps shrink with the clearance towards 0 and the loop never end, so it counts as 1 mm here
    min_step = fraction * max(env_margin, MIN_RESOLUTION_MARGIN) / D
    t = 0.0
    while True:
        q = q1 + dq * t
        frames = _fk(q, kin[0], kin[1], kin[2], kin[3], kin[4])
        c = _centres(frames, sph[0], sph[1])
        s, s_step = _self_step_grouped(frames, c, sph[3], sph[4], sph[5], Dp, Dg, self_margin)
        e = _scene_min(c[sph[6] :], sph[2][sph[6] :], scene, -1e9)
        if t > 0.0 and (s <= self_margin or e <= env_margin):
            return False
        if t >= 1.0:
            return True
        step_env = max(e - (1.0 - fraction) * env_margin, fraction * max(env_margin, MIN_RESOLUTION_MARGIN)) / D
        # the self step is not floored by the env resolution: a pair close to touching is
        # followed closely (down to 5 % of the fixed resolution, so the loop always ends)
        t = min(t + max(min(step_env, s_step), 0.05 * min_step), 1.0)


@_NJ
def _motion_valid_fixed(q1, q2, n, kin, sph, scene, env_margin, self_margin):
    """The fixed-resolution check that conservative advancement replaces (kept as a reference):
    q1 + t (q2 − q1) at t = k/n, k = 1..n, in bit-reversed order (far-apart states first)."""
    dq = q2 - q1
    bits = 0
    while (1 << bits) < n:
        bits += 1
    for i in range(1 << bits):
        k = 0
        v = i
        for _ in range(bits):
            k = (k << 1) | (v & 1)
            v >>= 1
        k += 1
        if k > n:
            continue
        if not _valid(q1 + dq * (k / n), kin, sph, scene, env_margin, self_margin):
            return False
    return True


@_NJ
def _distances_many(qs, kin, sph, scene, tcp):
    """Per configuration: every sphere's scene distance − radius (static spheres 1e9), the min
    self pair distance and the TCP position."""
    S = sph[2].shape[0]
    env = np.full((qs.shape[0], S), 1e9)
    selfd = np.empty(qs.shape[0])
    pos = np.empty((qs.shape[0], 3))
    for i in range(qs.shape[0]):
        frames = _fk(qs[i], kin[0], kin[1], kin[2], kin[3], kin[4])
        c = _centres(frames, sph[0], sph[1])
        for m in range(sph[6], S):
            env[i, m] = _scene_min(c[m : m + 1], sph[2][m : m + 1], scene, -1e9)
        selfd[i] = _self_min_grouped(frames, c, sph[3], sph[4], sph[5], -1e9)
        pos[i] = frames[tcp, :3, 3]
    return env, selfd, pos


@_NJ
def _clearances(q, kin, sph, scene):
    frames = _fk(q, kin[0], kin[1], kin[2], kin[3], kin[4])
    c = _centres(frames, sph[0], sph[1])
    e = _scene_min(c[sph[6] :], sph[2][sph[6] :], scene, -1e9)
    return e, _self_min_grouped(frames, c, sph[3], sph[4], sph[5], -1e9)


def _group_pairs(pairs, frame, local, rad):
    """Sort pairs by (frame_a, frame_b) and describe each group by its two bodies' bounding
    spheres (in their frames): the broad phase of the self-collision check."""
    key = frame[pairs[:, 0]] * 10_000 + frame[pairs[:, 1]]
    order = np.argsort(key, kind="stable")
    pairs, key = pairs[order], key[order]
    cuts = np.flatnonzero(np.diff(key)) + 1
    start = np.concatenate([[0], cuts, [len(pairs)]]).astype(np.int64) if len(pairs) else np.zeros(1, np.int64)
    fa, fb, ca, ra, cb, rb = [], [], [], [], [], []
    for g in range(len(start) - 1):
        grp = pairs[start[g] : start[g + 1]]
        for col, (fl, cl, rl) in ((0, (fa, ca, ra)), (1, (fb, cb, rb))):
            idx = np.unique(grp[:, col])
            centre = local[idx].mean(axis=0)
            fl.append(frame[idx[0]])
            cl.append(centre)
            rl.append(float((np.linalg.norm(local[idx] - centre, axis=1) + rad[idx]).max()))
    f64 = np.float64
    groups = (
        start,
        np.array(fa, np.int64),
        np.array(fb, np.int64),
        np.array(ca, f64).reshape(-1, 3),
        np.array(ra, f64),
        np.array(cb, f64).reshape(-1, 3),
        np.array(rb, f64),
    )
    return pairs, groups


@lru_cache(maxsize=4)
def _chain_tables(robot: RobotDescription) -> tuple[np.ndarray, np.ndarray]:
    """moves (F, dof): joint j moves frame f; lead (F, dof): summed link offsets from frame f's
    origin up the chain to joint j's frame (a bound on their distance)."""
    F = len(robot.frame_names)
    moves = np.zeros((F, robot.dof), dtype=bool)
    lead = np.zeros((F, robot.dof))
    for f in range(F):
        length, i = 0.0, f
        while i >= 0:
            j = robot.joint_index[i]
            if j >= 0:
                moves[f, j] = True
                lead[f, j] = length
            length += float(np.linalg.norm(robot.origin[i][:3, 3]))
            i = robot.parent[i]
    return moves, lead


class SphereChecker:
    """Validity of configurations and edges for one (scene, tool), in microseconds per state."""

    def __init__(
        self,
        scene,
        tool=None,
        robot: RobotDescription | None = None,
        spheres: SphereModel | None = None,
        env_margin: float = 0.01,
        self_margin: float = 0.0,
        resolution_fraction: float = 0.5,
        exempt_pairs=None,
    ):
        """``exempt_pairs`` (K, 2): self pairs left out of every check, as sphere indices of
        :class:`elmp.robot.model.RobotModel` (robot spheres, then the tool's) -- for a goal the
        sphere model calls self-colliding where the meshes are free (:meth:`self_violations`);
        the path is then mesh-checked like every other."""
        self.robot = robot or default_robot()
        sm = spheres or sphere_model(self.robot)
        self.env_margin, self.self_margin = float(env_margin), float(self_margin)
        self.kin = _kin_arrays(self.robot)
        tcp = self.robot.frame_index(self.robot.tcp)
        ts = np.zeros((0, 4)) if tool is None else np.asarray(tool.spheres, dtype=np.float64)
        M = sm.count
        # the fixed base's spheres first: the env checks skip the first n_static spheres
        static = sm.static_mask(self.robot)
        order = np.concatenate([np.flatnonzero(static), np.flatnonzero(~static)])
        inv = np.empty(M, dtype=np.int64)
        inv[order] = np.arange(M)
        self.n_static = int(static.sum())
        self._tcp = tcp
        frame = np.concatenate([sm.frame[order], np.full(len(ts), tcp)]).astype(np.int64)
        local = np.concatenate([sm.centres[order], ts[:, :3]]).astype(np.float64)
        rad = np.concatenate([sm.radii[order], ts[:, 3]]).astype(np.float64)
        hit = inv[sm.tool_pairs_links(self.robot)]
        tool_pairs = np.array([(M + t, h) for t in range(len(ts)) for h in hit], dtype=np.int64).reshape(-1, 2)
        pairs = np.concatenate([inv[sm.self_pairs.astype(np.int64)].reshape(-1, 2), tool_pairs])
        slot = np.concatenate([inv, M + np.arange(len(ts))])  # model sphere k -> its index here
        self.exempt_pairs = np.zeros((0, 2), np.int64) if exempt_pairs is None else np.asarray(
            exempt_pairs, dtype=np.int64).reshape(-1, 2)  # fmt: skip
        if len(self.exempt_pairs):
            if self.exempt_pairs.min() < 0 or self.exempt_pairs.max() >= len(slot):
                raise ValueError(f"exempt_pairs index a sphere outside 0..{len(slot) - 1}")
            drop = {tuple(sorted(x)) for x in slot[self.exempt_pairs].tolist()}
            keep = np.array([tuple(sorted(x)) not in drop for x in pairs.tolist()], dtype=bool)
            pairs = pairs[keep].reshape(-1, 2)
        pairs, groups = _group_pairs(pairs, frame, local, rad)
        pair_r = rad[pairs[:, 0]] + rad[pairs[:, 1]]
        self.sph = (frame, local, rad, pairs, pair_r, groups, np.int64(self.n_static))
        self._model_order = slot
        self._model_index = np.argsort(slot)  # index here -> model sphere
        self.scene = _scene_arrays(scene)
        self.lower, self.upper = self.robot.lower, self.robot.upper
        sphere_reach = self._sphere_reach(frame, local)
        self.reach = sphere_reach.max(axis=0)
        self.pair_reach = self._pair_reach(frame, sphere_reach, pairs)
        self.fraction = float(resolution_fraction)
        self.step = resolution_fraction * self.env_margin

    def _sphere_reach(self, frame, local) -> np.ndarray:
        """(S, dof): an upper bound on the distance of sphere s's centre from joint j's origin
        (0 where joint j does not move the sphere): the centre's offset plus the chain's link
        offsets between the joint and the sphere's frame."""
        moves, lead = _chain_tables(self.robot)
        return moves[frame] * (lead[frame] + np.linalg.norm(local, axis=1)[:, None])

    def _pair_reach(self, frame, sphere_reach, pairs) -> np.ndarray:
        """(P, dof): bound on how fast pair p's distance changes per unit |Δq_j|. Joints that
        move both spheres rigidly together (common ancestors) do not change it."""
        moves, _ = _chain_tables(self.robot)
        a, b = pairs[:, 0], pairs[:, 1]
        ma, mb = moves[frame[a]], moves[frame[b]]
        return (ma & ~mb) * sphere_reach[a] + (mb & ~ma) * sphere_reach[b]

    # ------------------------------------------------------------------ queries
    def valid(self, q) -> bool:
        q = np.asarray(q, dtype=np.float64)
        if np.any(q < self.lower - 1e-9) or np.any(q > self.upper + 1e-9):
            return False
        return bool(_valid(q, self.kin, self.sph, self.scene, self.env_margin, self.self_margin))

    def valid_in_bounds(self, q: np.ndarray) -> bool:
        """``valid`` for a float64 array already inside the joint limits (the planners' samples):
        the cheapest call, used from OMPL's validity callback."""
        return _valid(q, self.kin, self.sph, self.scene, self.env_margin, self.self_margin)

    def valid_many(self, qs) -> np.ndarray:
        qs = np.ascontiguousarray(np.atleast_2d(qs), dtype=np.float64)
        inside = np.all((qs >= self.lower - 1e-9) & (qs <= self.upper + 1e-9), axis=1)
        return inside & _valid_many(qs, self.kin, self.sph, self.scene, self.env_margin, self.self_margin)

    def edge_steps(self, q1, q2) -> int:
        d = float(np.sum(self.reach * np.abs(np.asarray(q2) - np.asarray(q1))))
        return max(1, math.ceil(d / self.step))

    def motion_valid(self, q1, q2) -> bool:
        """Every state of the edge (q1 excluded) at the motion resolution is valid."""
        q1 = np.asarray(q1, dtype=np.float64)
        q2 = np.asarray(q2, dtype=np.float64)
        if np.any(q2 < self.lower - 1e-9) or np.any(q2 > self.upper + 1e-9):
            return False
        return bool(
            _motion_valid(
                q1,
                q2,
                self.reach,
                self.pair_reach,
                self.kin,
                self.sph,
                self.scene,
                self.env_margin,
                self.self_margin,
                self.fraction,
            )
        )

    def path_valid(self, path) -> bool:
        path = np.asarray(path, dtype=np.float64)
        return self.valid(path[0]) and all(self.motion_valid(a, b) for a, b in zip(path[:-1], path[1:]))

    def distances_many(self, qs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """qs (N, dof) -> (scene distance − radius of every sphere (N, M + Mt), in the order of
        :class:`elmp.robot.model.RobotModel` — the robot's spheres, then the tool's —, with the
        fixed base's spheres at 1e9 as there; min self pair distance (N,); TCP position (N, 3))."""
        qs = np.ascontiguousarray(np.atleast_2d(qs), dtype=np.float64)
        env, selfd, pos = _distances_many(qs, self.kin, self.sph, self.scene, self._tcp)
        return env[:, self._model_order], selfd, pos

    def self_violations(self, q, margin: float | None = None) -> np.ndarray:
        """The self pairs (K, 2) closer than ``margin`` (default ``self_margin``) at q, as model
        sphere indices (see ``exempt_pairs``)."""
        from elmp.robot.compiled import fk_frames

        frame, local, rad, pairs, pair_r = self.sph[:5]
        F = fk_frames(self.robot, q)[0]
        c = np.einsum("mij,mj->mi", F[frame][:, :3, :3], local) + F[frame][:, :3, 3]
        d = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1) - pair_r
        bad = pairs[d <= (self.self_margin if margin is None else margin)]
        return self._model_index[bad].reshape(-1, 2)

    def clearances(self, q) -> tuple[float, float]:
        """(min env distance − radius over spheres, min self pair distance) at q."""
        e, s = _clearances(np.asarray(q, dtype=np.float64), self.kin, self.sph, self.scene)
        return float(e), float(s)
