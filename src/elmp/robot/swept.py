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
as a collision too — the check never calls a path free that it has not proven free.

Bodies and pairs are those of :class:`~elmp.robot.mesh_checker.MeshCollisionChecker`: each
link's convex hull, the tool's exact primitives, the scene's exact primitives (``coal``'s GJK
distances) or its point cloud (each point a ball of the cloud's radius; the distance to a hull
is its farthest face plane, a lower bound), the non-adjacent self pairs and the tool against the
links it may not touch; the fixed base is left out of environment pairs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from elmp.robot.description import PRISMATIC
from elmp.robot.joint_path import JointPath

#: a pair closer than this (m) where the path's motion can no longer be resolved is a contact
CONTACT_TOLERANCE_M = 1e-5
#: distance queries one path may take before the check gives up (reported as not certified)
MAX_QUERIES = 2_000_000
#: coal's DistanceRequest solves GJK to a relative tolerance of 1e-6: a distance is trusted only
#: after shrinking it by (a margin over) that
GJK_RELATIVE_SLACK = 1e-5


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
        if prims:
            reach = np.concatenate([self._link_reach, _reach(self.robot, frame[nl:], c_frame[nl:], radius[nl:])])
            moves = np.concatenate([self._link_moves, _moves(self.robot, frame[nl:])])
        else:
            reach, moves = self._link_reach, self._link_moves
        return names, geos, local, frame, centre, radius, reach, moves, prims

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
        names, geos, local, frame, centre_l, radius, reach, moves, prims = self._bodies(tool)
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
        oc = np.array([o.center for _, o in obstacles]).reshape(-1, 3)
        orad = np.array([o.bounding_radius for _, o in obstacles])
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
                q = path.evaluate(piece, mid)
                tv = np.maximum(path.variation(piece, a, mid), path.variation(piece, mid, b))
                tv *= 1.0 + 1e-9  # rounding
            rep.n_configurations += len(used)
            F = fk_frames(self.robot, q)
            T = np.einsum("nbij,bjk->nbik", F[:, frame], local)  # (n, nb, 4, 4)
            c = np.einsum("nbij,bj->nbi", T[..., :3, :3], centre_l) + T[..., :3, 3]
            D = np.einsum("kd,kd->k", weight[item_pair], tv[item_int])
            kp, A, B = kinds[item_pair], pa[item_pair], pb[item_pair]
            # bounding-sphere lower bounds
            lb = np.full(len(item_pair), -np.inf)
            e = kp == 0
            if e.any():
                lb[e] = np.linalg.norm(c[item_int[e], A[e]] - oc[B[e]], axis=1) - radius[A[e]] - orad[B[e]]
                # tighter where that does not resolve the pair: the obstacle's exact signed distance
                # at the body's bounding-sphere centre, less the sphere's radius (a large box's own
                # bounding sphere says little about a link near its face)
                open_ = np.flatnonzero(e & ~(lb > D))
                if len(open_):
                    ob_of = B[open_]
                    for y in np.unique(ob_of):
                        sel = open_[ob_of == y]
                        sd = obstacles[y][1].sdf(c[item_int[sel], A[sel]]) - radius[A[sel]]
                        lb[sel] = np.maximum(lb[sel], sd)
            s_ = kp == 2
            if s_.any():
                lb[s_] = np.linalg.norm(c[item_int[s_], A[s_]] - c[item_int[s_], B[s_]], axis=1) - radius[A[s_]] - \
                    radius[B[s_]]  # fmt: skip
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
