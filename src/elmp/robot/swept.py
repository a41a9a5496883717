"""Continuous collision checking of a joint path: the whole swept volume, no sampling gap.

Conservative advancement on exact distances. Over a sub-interval ``[a, b]`` of a path
(:class:`~elmp.robot.joint_path.JointPath`) no point of a body moves farther from where it is
at the midpoint ``m`` than

    D_b = Σ_j reach[b, j] · max(TV_j[a, m], TV_j[m, b])

where ``TV_j`` is joint ``j``'s exact total variation over the half-interval and ``reach[b, j]``
bounds the distance of any point of body ``b`` from joint ``j``'s axis — the lengths of the
rigid links between the joint and the body plus the body's bounding sphere, independent of the
configuration (a point's speed about a revolute axis is at most its distance to the axis times
the joint's speed). For a pair of bodies the relative motion counts only the joints that move
one of them and not the other (the shared ones move both rigidly). So when the exact distance
between two bodies at ``m`` exceeds their motion bound, they cannot touch anywhere in
``[a, b]``; otherwise the interval is halved and each half checked again, for that pair only.
A distance <= 0 at a midpoint is a collision on the path; a pair still unresolved when its
motion bound falls below ``tolerance`` (10 µm) is within that distance of contact and counted
as a collision too — the check never calls a path free that it has not proven free. Most
pairs need no exact distance: a lower bound on it already exceeds the motion bound — the bodies'
bounding balls, the obstacle's signed distance at a ball's centre, and each link hull covered by a
few balls that contain it exactly (:mod:`elmp.geometry.cover`), all in one compiled pass.

Bodies and pairs are those of :class:`~elmp.robot.mesh_checker.MeshCollisionChecker`: each
link's convex hull, the tool's exact primitives, the scene's exact primitives (``coal``'s GJK
distances) or its point cloud (each point a ball of the cloud's radius; the distance to a hull
is its farthest face plane, a lower bound), the non-adjacent self pairs and the tool against the
links it may not touch; the fixed base is left out of environment pairs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from elmp.geometry.compiled import _NJ, _box_dist, _cyl_dist
from elmp.robot.description import PRISMATIC
from elmp.robot.joint_path import JointPath

#: a pair closer than this (m) where the path's motion can no longer be resolved is a contact
CONTACT_TOLERANCE_M = 1e-5
#: distance queries one path may take before the check gives up (reported as not certified)
MAX_QUERIES = 2_000_000
#: coal's DistanceRequest solves GJK to a relative tolerance of 1e-6: a distance is trusted only
#: after shrinking it by (a margin over) that
GJK_RELATIVE_SLACK = 1e-5
#: balls per link hull in the bounds that spare distance queries (:mod:`elmp.geometry.cover`)
COVER_BALLS = 3


@dataclass
class SweptReport:
    """The verdict on one path. ``env_first`` / ``self_first``: ``(s, piece, pair)`` of the
    earliest collision found (pair = (body name, obstacle index or -1 for the cloud) or
    (body, body)); ``certified`` False when the budget or deadline ran out first (then the
    path is not verified, whatever else the report says)."""

    env: bool = False
    self: bool = False
    env_first: tuple | None = None
    self_first: tuple | None = None
    env_pairs: set = field(default_factory=set)
    self_pairs: set = field(default_factory=set)
    certified: bool = True
    n_configurations: int = 0
    n_queries: int = 0
    seconds: float = 0.0

    @property
    def free(self) -> bool:
        return self.certified and not (self.env or self.self)


@_NJ
def _cubic(c, j, piece, t):
    return ((c[0, piece, j] * t + c[1, piece, j]) * t + c[2, piece, j]) * t + c[3, piece, j]


@_NJ
def _variation(c, j, piece, ta, tb):
    """Total variation of joint j's cubic on ``piece`` over local parameters [ta, tb]: its values at
    ta, at the roots of its derivative inside (ta, tb) and at tb (the roots by the numerically
    stable form, as :meth:`~elmp.robot.joint_path.JointPath.variation`)."""
    A, B, C = 3.0 * c[0, piece, j], 2.0 * c[1, piece, j], c[2, piece, j]
    r1, r2 = ta, ta
    disc = B * B - 4.0 * A * C
    if disc >= 0.0:
        sq = math.sqrt(disc)
        qq = -0.5 * (B + (sq if B >= 0.0 else -sq))
        if A != 0.0:
            r1 = qq / A
            r2 = C / qq if qq != 0.0 else 0.0
        elif qq != 0.0:
            r2 = C / qq
        else:
            r2 = ta
    if not (ta < r1 < tb):
        r1 = ta
    if not (ta < r2 < tb):
        r2 = ta
    if r1 > r2:
        r1, r2 = r2, r1
    v0, v1, v2, v3 = _cubic(c, j, piece, ta), _cubic(c, j, piece, r1), _cubic(c, j, piece, r2), _cubic(c, j, piece, tb)
    return abs(v1 - v0) + abs(v2 - v1) + abs(v3 - v2)


@_NJ
def _interval_motion(coeffs, knots, piece, a, b):
    """For each interval [a_n, b_n] of piece ``piece_n``: q at its midpoint and, per joint, the
    larger total variation of its two halves -> (n, dof), (n, dof)."""
    n, dof = piece.shape[0], coeffs.shape[2]
    q = np.empty((n, dof))
    tv = np.empty((n, dof))
    for i in range(n):
        k = piece[i]
        ta, tb = a[i] - knots[k], b[i] - knots[k]
        tm = 0.5 * (a[i] + b[i]) - knots[k]
        for j in range(dof):
            q[i, j] = _cubic(coeffs, j, k, tm)
            tv[i, j] = max(_variation(coeffs, j, k, ta, tm), _variation(coeffs, j, k, tm, tb)) * (1.0 + 1e-9)
    return q, tv


@_NJ
def _tx(T, p):
    """T @ p for a rigid 4x4 T and a point p (3,) -> x, y, z."""
    return (T[0, 0] * p[0] + T[0, 1] * p[1] + T[0, 2] * p[2] + T[0, 3],
            T[1, 0] * p[0] + T[1, 1] * p[1] + T[1, 2] * p[2] + T[1, 3],
            T[2, 0] * p[0] + T[2, 1] * p[1] + T[2, 2] * p[2] + T[2, 3])  # fmt: skip


@_NJ
def _obstacle_sd(kind, y, o_R, o_c, o_prm, x, yy, z):
    """Signed distance of a world point to obstacle y of :func:`_obstacle_arrays` (the exact SDFs
    of :mod:`elmp.geometry.compiled`)."""
    dx, dy, dz = x - o_c[y, 0], yy - o_c[y, 1], z - o_c[y, 2]
    if kind == 2:
        return math.sqrt(dx * dx + dy * dy + dz * dz) - o_prm[y, 0]
    if kind == 0:
        return _box_dist(y, dx, dy, dz, o_R, o_prm)
    return _cyl_dist(y, dx, dy, dz, o_R, o_prm)


@_NJ
def _pair_bounds(item_int, item_pair, kinds, pa, pb, tv, weight, T, centre, radius, cover_c, cover_r,
                 o_kind, o_R, o_c, o_prm, o_rad):  # fmt: skip
    """Per work item (interval n, pair p): the pair's motion bound D over the interval and a lower
    bound on its distance at the midpoint -> lb (m,), D (m,). Environment pairs: the bounding
    balls, then the obstacle's signed distance at the body's cover-ball centres less their radii;
    self pairs: the bounding balls, then the nearest pair of cover balls; the cloud: -inf (its
    query decides)."""
    m, dof, K = item_int.shape[0], weight.shape[1], cover_c.shape[1]
    lb = np.empty(m)
    D = np.empty(m)
    for i in range(m):
        n, p = item_int[i], item_pair[i]
        d = 0.0
        for j in range(dof):
            d += weight[p, j] * tv[n, j]
        D[i] = d
        kind, a = kinds[p], pa[p]
        if kind == 1:
            lb[i] = -np.inf
            continue
        Ta = T[n, a]
        ax, ay, az = _tx(Ta, centre[a])
        if kind == 0:
            y = pb[p]
            ex, ey, ez = ax - o_c[y, 0], ay - o_c[y, 1], az - o_c[y, 2]
            best = math.sqrt(ex * ex + ey * ey + ez * ez) - radius[a] - o_rad[y]
            if best <= d:
                best = max(best, _obstacle_sd(o_kind[y], y, o_R, o_c, o_prm, ax, ay, az) - radius[a])
            if best <= d:
                cov = np.inf
                for k in range(K):
                    cx, cy, cz = _tx(Ta, cover_c[a, k])
                    cov = min(cov, _obstacle_sd(o_kind[y], y, o_R, o_c, o_prm, cx, cy, cz) - cover_r[a, k])
                best = max(best, cov)
            lb[i] = best
            continue
        b = pb[p]
        Tb = T[n, b]
        bx, by, bz = _tx(Tb, centre[b])
        ex, ey, ez = ax - bx, ay - by, az - bz
        best = math.sqrt(ex * ex + ey * ey + ez * ez) - radius[a] - radius[b]
        if best <= d:
            wb = np.empty((K, 3))
            for k in range(K):
                wb[k, 0], wb[k, 1], wb[k, 2] = _tx(Tb, cover_c[b, k])
            cov = np.inf
            for k in range(K):
                cx, cy, cz = _tx(Ta, cover_c[a, k])
                for l in range(K):
                    ex, ey, ez = cx - wb[l, 0], cy - wb[l, 1], cz - wb[l, 2]
                    cov = min(cov, math.sqrt(ex * ex + ey * ey + ez * ez) - cover_r[a, k] - cover_r[b, l])
            best = max(best, cov)
        lb[i] = best
    return lb, D


def _obstacle_arrays(obstacles) -> tuple:
    """The non-padding obstacles as :func:`_pair_bounds` takes them: kind (0 box, 1 cylinder, 2
    sphere), rotation, centre, parameters (half extents / radius, half height / radius), bounding radius."""
    n = len(obstacles)
    kind, R, c = np.zeros(n, dtype=np.int64), np.zeros((n, 3, 3)), np.zeros((n, 3))
    prm, rad = np.zeros((n, 3)), np.zeros(n)
    for i, (_, o) in enumerate(obstacles):
        R[i], c[i], rad[i] = o.T[:3, :3], o.T[:3, 3], o.bounding_radius
        if o.type == "box":
            prm[i] = o.half_extents
        elif o.type == "cylinder":
            kind[i], prm[i, :2] = 1, (o.radius, 0.5 * o.height)
        else:
            kind[i], prm[i, 0] = 2, o.radius
    return kind, R, c, prm, rad


def _reach(robot, frames: np.ndarray, centre: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(nb, dof): for body b on frame ``frames[b]`` (bounding sphere ``centre`` in that frame,
    ``radius``), an upper bound on the distance of any of its points from each actuated joint
    that moves it (0 for joints that do not)."""
    from elmp.robot.compiled import kin_arrays

    origin, parent, jidx, _, _ = kin_arrays(robot)
    seg = np.linalg.norm(origin[:, :3, 3], axis=1)  # |o_i − o_parent(i)|, fixed
    out = np.zeros((len(frames), robot.dof))
    for b, f in enumerate(frames):
        length = float(np.linalg.norm(centre[b]) + radius[b])  # from frame f's origin
        i = int(f)
        while i >= 0:
            k = int(jidx[i])
            if k >= 0:
                if robot.joint_type[i] == PRISMATIC:
                    out[b, k] = 1.0  # a translation moves every point by the joint's change
                    length += float(max(abs(robot.lower[k]), abs(robot.upper[k])))
                else:
                    out[b, k] = length
            length += float(seg[i])
            i = int(parent[i])
    return out


#: bump when :func:`elmp.geometry.cover.convex_cover` changes (the covers are cached on disk)
COVER_VERSION = 1


def _link_covers(robot, links, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Each collision link's hull covered by ``k`` balls (:func:`elmp.geometry.cover.convex_cover`,
    in the link frame) -> centres (L, k, 3), radii (L, k); cached on disk beside the hulls, keyed
    by the same meshes."""
    from elmp.cache import cache_dir, digest, load_npz, save_npz
    from elmp.robot.spheres import HULL_VERSION, _mesh_hash, link_hulls

    links = list(links)
    path = f"{cache_dir()}/covers-{robot.name}-{digest(COVER_VERSION, HULL_VERSION, _mesh_hash(robot), links, k)}.npz"
    z = load_npz(path)
    if z is None:
        from elmp.geometry.cover import convex_cover

        hulls = link_hulls(robot)
        cover = [convex_cover(hulls[n][0], hulls[n][1], k) for n in links]
        z = {"centres": np.array([c for c, _ in cover]), "radii": np.array([r for _, r in cover])}
        save_npz(path, z)
    return z["centres"], z["radii"]


def _moves(robot, frames: np.ndarray) -> np.ndarray:
    """(nb, dof) bool: joint j is on body b's chain."""
    from elmp.robot.compiled import kin_arrays

    _, parent, jidx, _, _ = kin_arrays(robot)
    out = np.zeros((len(frames), robot.dof), dtype=bool)
    for b, f in enumerate(frames):
        i = int(f)
        while i >= 0:
            if jidx[i] >= 0:
                out[b, jidx[i]] = True
            i = int(parent[i])
    return out


class SweptChecker:
    """Continuous checks of joint paths for one robot (wraps a
    :class:`~elmp.robot.mesh_checker.MeshCollisionChecker`: its hulls, pairs and static links)."""

    def __init__(self, mesh_checker=None):
        from elmp.robot.mesh_checker import mesh_checker as shared

        self.mesh = mesh_checker or shared()
        self.robot = self.mesh.robot
        self._link_reach = _reach(self.robot, self.mesh.frame_idx, self.mesh.hull_centre, self.mesh.hull_radius)
        self._link_moves = _moves(self.robot, self.mesh.frame_idx)
        self._tcp = self.robot.frame_index(self.robot.tcp)
        self._link_cover = _link_covers(self.robot, self.mesh.links, COVER_BALLS)

    # ------------------------------------------------------------------------------- setup
    def _bodies(self, tool):
        from elmp.robot.mesh_checker import coal_shape

        m = self.mesh
        prims = list(tool.primitives) if tool is not None else []
        nl = len(m.links)
        names = list(m.links) + [f"tool[{j}]" for j in range(len(prims))]
        geos = list(m.hulls) + [coal_shape(p) for p in prims]
        local = np.concatenate([np.repeat(np.eye(4)[None], nl, 0), np.array([p.T for p in prims]).reshape(-1, 4, 4)])
        frame = np.concatenate([m.frame_idx, np.full(len(prims), self._tcp)]).astype(int)
        centre = np.concatenate([m.hull_centre, np.zeros((len(prims), 3))])  # in the body's own frame
        radius = np.concatenate([m.hull_radius, [p.bounding_radius for p in prims]])
        # reach is measured from the frame's origin: the tool's centre in the TCP frame
        c_frame = np.concatenate([m.hull_centre, local[nl:, :3, 3]]) if prims else m.hull_centre
        cc, cr = self._link_cover
        if prims:
            reach = np.concatenate([self._link_reach, _reach(self.robot, frame[nl:], c_frame[nl:], radius[nl:])])
            moves = np.concatenate([self._link_moves, _moves(self.robot, frame[nl:])])
            K = cc.shape[1]  # a tool primitive's cover: its own bounding ball, repeated
            cc = np.concatenate([cc, np.repeat(centre[nl:, None], K, 1)])
            cr = np.concatenate([cr, np.repeat(radius[nl:, None], K, 1)])
        else:
            reach, moves = self._link_reach, self._link_moves
        return names, geos, local, frame, centre, radius, reach, moves, prims, cc, cr

    # ------------------------------------------------------------------------------- check
    def check(
        self,
        path: JointPath,
        scene=None,
        tool=None,
        *,
        tolerance: float = CONTACT_TOLERANCE_M,
        max_queries: int = MAX_QUERIES,
        deadline: float | None = None,
        allowed=(),
    ) -> SweptReport:
        """Check the whole of ``path`` (robot holding ``tool`` in ``scene``) -> :class:`SweptReport`.
        ``allowed``: pairs of names exempt (:func:`~elmp.robot.mesh_checker.allowed_body_pairs`).

        ``deadline``: a ``time.monotonic()`` value after which the check stops uncertified."""
        import coal

        from elmp.robot.compiled import fk_frames
        from elmp.robot.mesh_checker import CLOUD_OBSTACLE, allowed_body_pairs, coal_shape

        t_start = time.perf_counter()
        m = self.mesh
        names, geos, local, frame, centre_l, radius, reach, moves, prims, cover_c, cover_r = self._bodies(tool)
        nl, nb = len(m.links), len(names)
        obstacles = [(i, o) for i, o in enumerate(scene.obstacles if scene is not None else ()) if not o.is_padding]
        cloud = getattr(scene, "cloud", None) if scene is not None else None
        moving = [b for b in range(nb) if b not in m.static_links]
        # pairs: kind 0 = env primitive, 1 = env cloud, 2 = self
        env_ok, self_ok = allowed_body_pairs(allowed, names, tool, [o for _, o in obstacles])
        kinds, pa, pb = [], [], []
        for b in moving:
            for k in range(len(obstacles)):
                if (b, k) not in env_ok:
                    kinds.append(0), pa.append(b), pb.append(k)
            if cloud is not None:
                kinds.append(1), pa.append(b), pb.append(-1)
        self_pairs = list(m.self_pairs) + [(nl + j, i) for j in range(len(prims)) for i in m.tool_links]
        for a, b in self_pairs:
            if (a, b) not in self_ok:
                kinds.append(2), pa.append(a), pb.append(b)
        kinds, pa, pb = np.array(kinds, dtype=int), np.array(pa, dtype=int), np.array(pb, dtype=int)
        rep = SweptReport()
        if len(kinds) == 0:
            rep.seconds = time.perf_counter() - t_start
            return rep
        ogeo = [coal_shape(o) for _, o in obstacles]
        otf = [coal.Transform3s(np.ascontiguousarray(o.T[:3, :3]), np.ascontiguousarray(o.T[:3, 3]))
               for _, o in obstacles]  # fmt: skip
        o_arrays = _obstacle_arrays(obstacles)
        # relative-motion weights per pair: joints moving one body and not the other
        wa = np.where(kinds[:, None] == 2, reach[pa] * (moves[pa] & ~moves[np.where(kinds == 2, pb, 0)]), reach[pa])
        wb = np.where(kinds[:, None] == 2, reach[np.where(kinds == 2, pb, 0)] *
                      (moves[np.where(kinds == 2, pb, 0)] & ~moves[pa]), 0.0)  # fmt: skip
        weight = wa + wb  # (P, dof)
        req = coal.DistanceRequest()

        # work items: intervals of pieces, one row per (interval, pair)
        if path.n_pieces == 0:
            it_piece, it_a, it_b = np.zeros(1, dtype=int), np.zeros(1), np.zeros(1)
        else:
            it_piece = np.arange(path.n_pieces)
            it_a, it_b = path.knots[:-1].copy(), path.knots[1:].copy()
        n_int = len(it_piece)
        P = len(kinds)
        item_int = np.repeat(np.arange(n_int), P)
        item_pair = np.tile(np.arange(P), n_int)
        first = {0: None, 2: None}  # kind group (env 0, self 2) -> earliest s found

        def group(k):
            return 2 if k == 2 else 0

        while len(item_int):
            if rep.n_queries > max_queries or (deadline is not None and time.monotonic() > deadline):
                rep.certified = False
                break
            # drop items that cannot give an earlier collision of a kind already found
            keep = np.ones(len(item_int), dtype=bool)
            for g in (0, 2):
                if first[g] is not None:
                    in_g = (kinds[item_pair] == 2) if g == 2 else (kinds[item_pair] != 2)
                    keep &= ~(in_g & (it_a[item_int] >= first[g]))
            item_int, item_pair = item_int[keep], item_pair[keep]
            if not len(item_int):
                break
            used, item_int = np.unique(item_int, return_inverse=True)
            piece, a, b = it_piece[used], it_a[used], it_b[used]
            mid = 0.5 * (a + b)
            if path.n_pieces == 0:
                q = path.point[None].repeat(len(used), 0)
                tv = np.zeros((len(used), path.dof))
            else:
                q, tv = _interval_motion(path.coeffs, path.knots, piece, a, b)
            rep.n_configurations += len(used)
            F = fk_frames(self.robot, q)
            T = np.einsum("nbij,bjk->nbik", F[:, frame], local)  # (n, nb, 4, 4)
            kp, A, B = kinds[item_pair], pa[item_pair], pb[item_pair]
            # lower bounds from the bodies' bounding and cover balls (compiled; :func:`_pair_bounds`)
            lb, D = _pair_bounds(item_int, item_pair, kinds, pa, pb, tv, weight, T, centre_l, radius, cover_c,
                                 cover_r, *o_arrays)  # fmt: skip
            c = None if cloud is None else np.einsum("nbij,bj->nbi", T[..., :3, :3], centre_l) + T[..., :3, 3]
            todo = np.flatnonzero(~(lb > D))
            dist = np.full(len(item_pair), np.inf)
            # the queries, in a loop over plain Python values (numpy scalars cost more to index and
            # pass than the distance itself); each body's pose at each configuration built once
            Rot = np.ascontiguousarray(T[..., :3, :3])
            pos = np.ascontiguousarray(T[..., :3, 3])
            tfs: dict = {}
            out = []
            new_result, distance = coal.DistanceResult, coal.distance
            for k, n, kind, x, y in zip(todo.tolist(), item_int[todo].tolist(), kp[todo].tolist(),
                                        A[todo].tolist(), B[todo].tolist()):  # fmt: skip
                if kind == 1:
                    out.append(self._cloud_distance(cloud, T[n, x], c[n, x], radius[x], D[k], x, nl, prims))
                    continue
                tx = tfs.get((n, x))
                if tx is None:
                    tx = tfs[(n, x)] = coal.Transform3s(Rot[n, x], pos[n, x])
                if kind == 0:
                    out.append(distance(geos[x], tx, ogeo[y], otf[y], req, new_result()))
                else:
                    ty = tfs.get((n, y))
                    if ty is None:
                        ty = tfs[(n, y)] = coal.Transform3s(Rot[n, y], pos[n, y])
                    out.append(distance(geos[x], tx, geos[y], ty, req, new_result()))
            rep.n_queries += len(out)
            if out:
                dist[todo] = out
            # coal's GJK distance may overstate the true one by its relative tolerance (1e-6): certify
            # only with that margin
            certified = (lb > D) | (dist * (1.0 - GJK_RELATIVE_SLACK) - 1e-9 > D)
            hit = ~certified & ((dist <= 0) | (D < tolerance))
            for k in np.flatnonzero(hit):
                n, kind, x, y = item_int[k], kp[k], A[k], B[k]
                s_hit = float(mid[n])
                g = group(kind)
                if kind == 2:
                    pair = (names[x], names[y])
                    rep.self = True
                    rep.self_pairs.add(pair)
                else:
                    pair = (names[x], CLOUD_OBSTACLE if kind == 1 else obstacles[y][0])
                    rep.env = True
                    rep.env_pairs.add(pair)
                if first[g] is None or s_hit < first[g]:
                    first[g] = s_hit
                    hit_rec = (s_hit, int(piece[n]), pair)
                    if g == 2:
                        rep.self_first = hit_rec
                    else:
                        rep.env_first = hit_rec
            split = np.flatnonzero(~certified & ~hit)
            if not len(split):
                break
            # children: [a, m] and [m, b] of each interval that has an unresolved pair
            parents = np.unique(item_int[split])
            child_of = np.full(len(used), -1)
            child_of[parents] = np.arange(len(parents))
            n_par = len(parents)
            it_piece = np.concatenate([piece[parents], piece[parents]])
            it_a = np.concatenate([a[parents], mid[parents]])
            it_b = np.concatenate([mid[parents], b[parents]])
            ci = child_of[item_int[split]]
            item_int = np.concatenate([ci, ci + n_par])
            item_pair = np.concatenate([item_pair[split], item_pair[split]])
        rep.seconds = time.perf_counter() - t_start
        return rep

    def _cloud_distance(self, cloud, T, centre, radius, D, body, n_links, prims) -> float:
        """A lower bound on the distance of body ``body`` (pose ``T``) to the cloud, exact enough
        to certify it clear by ``D``: +inf when no point is within reach."""
        rho = cloud.radius
        idx = cloud.tree.query_ball_point(centre, radius + rho + D)
        if not idx:
            return np.inf
        return float(self.mesh.point_distances(body, T, cloud.points[idx], n_links, prims).min() - rho)


_CHECKERS: dict = {}


def swept_checker(mesh_checker=None) -> SweptChecker:
    """The shared :class:`SweptChecker` of a mesh checker (default: the shared one)."""
    from elmp.robot.mesh_checker import mesh_checker as shared

    m = mesh_checker or shared()
    if id(m) not in _CHECKERS or _CHECKERS[id(m)].mesh is not m:
        _CHECKERS[id(m)] = SweptChecker(m)
    return _CHECKERS[id(m)]
