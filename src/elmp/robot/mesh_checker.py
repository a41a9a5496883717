"""Mesh-based collision checking, independent of the sphere model.

Every link is its collision mesh's convex hull (as pybullet and most physics engines treat a
link mesh), the tool is its exact primitives, obstacles are exact boxes / cylinders / spheres;
narrow phase is ``coal`` (exact GJK/EPA), after a bounding-sphere broad phase in numpy.

Self-collision pairs: all pairs of non-adjacent links, minus MoveIt-style *default* pairs whose
hulls already touch at the neutral configuration or in >= 95 % of random configurations (those
contacts are modelling artefacts of the hulls, not motions to avoid); the tool is checked
against every link except the ones it may touch (hand, fingers, link7, link8).

Environment contacts are checked for the links that move and the tool; the fixed base
(:attr:`~elmp.robot.description.RobotDescription.static_links`, ``panda_link0``) is left out,
as in the sphere checkers: its contact with the scene is the robot's mount (e.g. robometrics'
``cube_robot_stand``, whose top face is the base's z = 0 plane), the same at every configuration,
not a collision of the motion. The base still counts for self-collision.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.robot.compiled import fk_frames
from elmp.robot.description import RobotDescription, default_robot


def _coal():
    import coal

    return coal


def coal_shape(prim):
    coal = _coal()
    if isinstance(prim, Box):
        return coal.Box(*(2 * np.asarray(prim.half_extents)))
    if isinstance(prim, Cylinder):
        return coal.Cylinder(prim.radius, prim.height)
    if isinstance(prim, Sphere):
        return coal.Sphere(prim.radius)
    raise TypeError(type(prim))


def _tf(T: np.ndarray):
    return _coal().Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


#: the obstacle index of a collision with a scene's point cloud (primitives count from 0)
CLOUD_OBSTACLE = -1


@dataclass
class CollisionReport:
    env: bool = False
    self: bool = False
    env_pairs: list = field(default_factory=list)  # (body, obstacle index)
    self_pairs: list = field(default_factory=list)  # (body, body)

    @property
    def free(self) -> bool:
        return not (self.env or self.self)


#: bump when :meth:`MeshCollisionChecker._self_pairs` changes
SELF_PAIRS_VERSION = 1


class MeshCollisionChecker:
    def __init__(self, robot: RobotDescription | None = None, n_pair_samples: int = 1000, seed: int = 0):
        from elmp.robot.spheres import link_hulls

        coal = _coal()
        self.robot = robot or default_robot()
        self.links = self.robot.collision_links
        self.frame_idx = np.array([self.robot.frame_index(n) for n in self.links])
        self.hulls, self.hull_centre, self.hull_radius, self.hull_planes = [], [], [], []
        hulls = link_hulls(self.robot)
        for name in self.links:
            V, F, N = hulls[name]
            pts = coal.StdVec_Vec3s()
            pts.extend(list(V))
            self.hulls.append(coal.Convex.convexHull(pts, False, ""))
            c = 0.5 * (V.min(axis=0) + V.max(axis=0))
            self.hull_centre.append(c)
            self.hull_radius.append(float(np.linalg.norm(V - c, axis=1).max()))
            # the hull as half-spaces n·x <= d (for the point-cloud check)
            self.hull_planes.append((N, np.einsum("fi,fi->f", N, V[F[:, 0]])))
        self.hull_centre = np.asarray(self.hull_centre)
        self.hull_radius = np.asarray(self.hull_radius)
        self.tool_links = [i for i, n in enumerate(self.links) if n not in self.robot.tool_allowed_links]
        # the fixed base (panda_link0) is not checked against the scene, only for self-collision
        self.static_links = [i for i, n in enumerate(self.links) if n in self.robot.static_links]
        self._req = coal.CollisionRequest()
        self.self_pairs = self._cached_self_pairs(n_pair_samples, seed)

    # --------------------------------------------------------------------------- setup
    def _cached_self_pairs(self, n: int, seed: int) -> list[tuple[int, int]]:
        """:meth:`_self_pairs`, cached on disk keyed by everything it depends on (the hulls'
        meshes, the kinematics, the limits, ``n``, ``seed``): 45,000 hull collisions otherwise."""
        from elmp.cache import cache_dir, digest, load_json, save_json
        from elmp.robot.spheres import _mesh_hash

        r = self.robot
        key = digest(SELF_PAIRS_VERSION, _mesh_hash(r), list(self.links), r.origin, r.axis, list(r.parent),
                     list(r.joint_type), list(r.joint_index), list(r.fixed_value), r.lower, r.upper, r.neutral,
                     [[r.adjacent(a, b) for b in self.links] for a in self.links], n, seed)  # fmt: skip
        path = f"{cache_dir()}/self-pairs-{r.name}-{key}.json"
        pairs = load_json(path)
        if pairs is None:
            pairs = self._self_pairs(n, seed)
            save_json(path, [list(p) for p in pairs])
        return [(int(a), int(b)) for a, b in pairs]

    def _self_pairs(self, n: int, seed: int) -> list[tuple[int, int]]:
        cand = [
            (a, b)
            for a in range(len(self.links))
            for b in range(a + 1, len(self.links))
            if not self.robot.adjacent(self.links[a], self.links[b])
        ]
        rng = np.random.default_rng(seed)
        qs = np.concatenate(
            [self.robot.neutral[None], rng.uniform(self.robot.lower, self.robot.upper, (n, self.robot.dof))]
        )
        frames = self._link_frames(qs)
        hits = np.zeros((len(qs), len(cand)), dtype=bool)
        for k in range(len(qs)):
            for p, (a, b) in enumerate(cand):
                hits[k, p] = self._collide(self.hulls[a], frames[k, a], self.hulls[b], frames[k, b])
        default = hits[0] | (hits[1:].mean(axis=0) >= 0.95)
        return [pq for pq, d in zip(cand, default) if not d]

    def _link_frames(self, qs: np.ndarray) -> np.ndarray:
        """qs (N,dof) -> T_world_link (N, L, 4, 4)."""
        return fk_frames(self.robot, qs)[:, self.frame_idx]

    def _collide(self, g1, T1, g2, T2) -> bool:
        coal = _coal()
        res = coal.CollisionResult()
        return bool(coal.collide(g1, _tf(T1), g2, _tf(T2), self._req, res))

    # --------------------------------------------------------------------------- queries
    def check(self, q, scene=None, tool=None, stop_at_first: bool = False, allowed=()) -> CollisionReport:
        """Check one configuration q (dof,) of the robot holding ``tool`` in ``scene``."""
        return self.check_many(np.asarray(q)[None], scene, tool, stop_at_first, allowed)[0]

    def check_many(self, qs, scene=None, tool=None, stop_at_first: bool = False, allowed=()) -> list[CollisionReport]:
        """Check each row of qs (N,dof); env and self collisions are reported separately.
        ``allowed``: pairs of names exempt from the check (:func:`allowed_body_pairs`).

        Broad phase (bounding spheres of hulls, primitives) is vectorised over all configurations;
        coal runs only on the pairs whose bounding spheres overlap."""
        coal = _coal()
        qs = np.atleast_2d(np.asarray(qs, dtype=np.float64))
        F = fk_frames(self.robot, qs)
        N, nl = len(qs), len(self.links)
        obstacles = [o for o in (scene.obstacles if scene is not None else ()) if not o.is_padding]
        tool_prims = list(tool.primitives) if tool is not None else []
        # bodies: links (hulls) then tool primitives; their world transforms (N, nb, 4, 4)
        T_tcp = F[:, self.robot.frame_index(self.robot.tcp)]
        T_tool = np.einsum("nij,pjk->npik", T_tcp, np.array([p.T for p in tool_prims]).reshape(-1, 4, 4))
        T_body = np.concatenate([F[:, self.frame_idx], T_tool], axis=1)
        names = list(self.links) + [f"tool[{j}]" for j in range(len(tool_prims))]
        geos = list(self.hulls) + [coal_shape(p) for p in tool_prims]
        local_c = np.concatenate([self.hull_centre, np.zeros((len(tool_prims), 3))])
        rad = np.concatenate([self.hull_radius, [p.bounding_radius for p in tool_prims]])
        centre = np.einsum("nbij,bj->nbi", T_body[..., :3, :3], local_c) + T_body[..., :3, 3]
        env_ok, self_ok = allowed_body_pairs(allowed, names, tool, obstacles)
        # environment candidates (N, nb, no)
        if obstacles:
            oc = np.array([o.center for o in obstacles])
            orad = np.array([o.bounding_radius for o in obstacles])
            near = np.linalg.norm(centre[:, :, None] - oc[None, None], axis=-1) <= rad[None, :, None] + orad[None, None]
            near[:, self.static_links] = False
            for b, oi in env_ok:
                near[:, b, oi] = False
            ogeo = [coal_shape(o) for o in obstacles]
            otf = [_tf(o.T) for o in obstacles]
        else:
            near = np.zeros((N, len(names), 0), dtype=bool)
        # self candidates (N, P)
        pairs = list(self.self_pairs) + [(nl + j, i) for j in range(len(tool_prims)) for i in self.tool_links]
        if self_ok:
            pairs = [pq for pq in pairs if pq not in self_ok]
        pa = np.array([a for a, _ in pairs], dtype=int)
        pb = np.array([b for _, b in pairs], dtype=int)
        pnear = np.linalg.norm(centre[:, pa] - centre[:, pb], axis=-1) <= rad[pa] + rad[pb]
        cloud = getattr(scene, "cloud", None) if scene is not None else None
        cloud_hits = self._cloud_hits(cloud, T_body, centre, rad, nl, tool_prims) if cloud is not None else None
        reports = []
        for k in range(N):
            rep = CollisionReport()
            if cloud_hits is not None and cloud_hits[k]:
                rep.env = True
                rep.env_pairs.extend((names[b], CLOUD_OBSTACLE) for b in cloud_hits[k])
            tfs: dict[int, object] = {}

            def tf(b, k=k, tfs=tfs):
                if b not in tfs:
                    tfs[b] = _tf(T_body[k, b])
                return tfs[b]

            for b, oi in zip(*np.nonzero(near[k])):
                if coal.collide(geos[b], tf(b), ogeo[oi], otf[oi], self._req, coal.CollisionResult()):
                    rep.env = True
                    rep.env_pairs.append((names[b], int(oi)))
                    if stop_at_first:
                        break
            if not (rep.env and stop_at_first):
                for p in np.flatnonzero(pnear[k]):
                    a, b = pa[p], pb[p]
                    if coal.collide(geos[a], tf(a), geos[b], tf(b), self._req, coal.CollisionResult()):
                        rep.self = True
                        rep.self_pairs.append((names[a], names[b]))
                        if stop_at_first:
                            break
            reports.append(rep)
        return reports

    def _cloud_hits(self, cloud, T_body, centre, rad, n_links: int, tool_prims) -> list[list[int]]:
        """Per configuration, the bodies that touch the cloud: a point within ``cloud.radius`` of a
        link's convex hull (its farthest face plane: exact against faces, conservative near edges
        and corners, where it may call a point up to the radius closer than it is) or of a tool
        primitive (exact SDF, in the primitive's own frame). Candidates come from the KD-tree, within
        each body's bounding sphere plus the radius."""
        N, nb = centre.shape[:2]
        moving = [b for b in range(nb) if b not in self.static_links]
        out = [[] for _ in range(N)]
        rho = cloud.radius
        for k in range(N):
            balls = cloud.tree.query_ball_point(centre[k, moving], rad[moving] + rho)
            for b, idx in zip(moving, balls):
                if idx and (self.point_distances(b, T_body[k, b], cloud.points[idx], n_links, tool_prims) < rho).any():
                    out[k].append(b)
        return out

    def point_distances(self, body: int, T, points, n_links: int, tool_prims) -> np.ndarray:
        """Lower bounds on the distances (m, negative inside) of world ``points`` (K, 3) to body
        ``body`` at pose ``T`` (4, 4): a link hull's farthest face plane (exact against faces,
        conservative near edges and corners), a tool primitive's exact SDF — both read in the
        body's own frame. The one geometry of every cloud check (this checker's, the continuous
        one's)."""
        local = (np.asarray(points) - T[:3, 3]) @ T[:3, :3]  # Rᵀ (p − t) as rows
        if body < n_links:
            nrm, d = self.hull_planes[body]
            return (local @ nrm.T - d).max(axis=1)
        return tool_prims[body - n_links]._sdf_local(local)

    def free(self, qs, scene=None, tool=None) -> np.ndarray:
        """(N,) bool: True where configuration i is free of env and self collision."""
        return np.array([r.free for r in self.check_many(qs, scene, tool, stop_at_first=True)])


def _entry_matches(entry: str, names) -> bool:
    """An allowed-contacts entry names a body: ``*`` (anything), a name, or an object's id (its
    primitives are ``<id>/<k>``)."""
    return entry == "*" or any(entry == n or n.startswith(entry + "/") for n in names)


def allowed_body_pairs(allowed, body_names, tool, obstacles) -> tuple[set, set]:
    """The pairs a problem's ``allowed_contacts`` (pairs of names: robot links, obstacle names or
    ids, the held tool as ``tool`` or its name / an attached object's id, ``*`` for anything)
    exempt from the check -> ({(body, obstacle)}, {(body, body)}), indices into ``body_names``
    (links, then ``tool[j]``) and ``obstacles`` (the primitives checked, in order)."""
    if not allowed:
        return set(), set()
    tool_names = {"tool"} | ({tool.name, *tool.name.split("+")} if tool is not None else set())
    aliases = [{n} if not n.startswith("tool[") else tool_names for n in body_names]
    onames = [{o.name} if o.name else set() for o in obstacles]
    env, slf = set(), set()
    for a, b in allowed:
        for x, y in ((a, b), (b, a)):
            bodies = [i for i, al in enumerate(aliases) if _entry_matches(x, al)]
            if not bodies:
                continue
            env |= {(i, k) for i in bodies for k, on in enumerate(onames) if on and _entry_matches(y, on)}
            slf |= {(i, j) for i in bodies for j, al in enumerate(aliases) if i != j and _entry_matches(y, al)}
    return env, slf | {(j, i) for i, j in slf}


def mesh_checker(robot: RobotDescription | None = None) -> MeshCollisionChecker:
    """A shared checker per robot (default :func:`~elmp.robot.description.default_robot`;
    building the hulls and pair list takes about a second)."""
    return _mesh_checker(robot or default_robot())


@lru_cache(maxsize=6)
def _mesh_checker(robot: RobotDescription) -> MeshCollisionChecker:
    return MeshCollisionChecker(robot)
