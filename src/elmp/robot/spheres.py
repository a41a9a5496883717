"""Collision spheres fitted automatically to the robot's link collision meshes.

No hand-typed sphere tables: :func:`fit_link_spheres` solves a greedy set cover per link.
Surface samples of the link mesh (and of its convex hull) must each lie within ``tolerance``
of the union of spheres; candidate spheres are centred at interior points of the hull with
radius = distance to the hull's boundary + a protrusion from a small ladder. The greedy pick
takes, at each step, the candidate covering the most still-uncovered samples (ties: smaller
protrusion), then redundant spheres are pruned. Coverage is verified on fresh samples.

Self-collision pairs follow MoveIt's setup assistant: pairs of non-adjacent links, minus the
pairs that never come within ``margin`` of each other over many random valid configurations.

Results are deterministic and cached on disk (``$ELMP_CACHE``, default ``~/.cache/elmp``),
keyed by the mesh files' content and the fit parameters.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from elmp.cache import cache_dir, load_json, save_json
from elmp.robot.description import RobotDescription

FIT_VERSION = 2


@dataclass(frozen=True)
class FitParams:
    tolerance: float = 0.003  # fit tolerance (m) on the samples
    verify: float = 0.005  # every fresh surface sample must lie within this of the union
    protrusions: tuple[float, ...] = (0.0, 0.005, 0.01, 0.015, 0.02, 0.025)
    n_targets: int = 2500
    n_candidates: int = 1500
    refine_rounds: int = 6
    seed: int = 0


def load_link_mesh(robot: RobotDescription, link: str):
    """All collision meshes of ``link`` merged into one trimesh, in the link frame."""
    import trimesh

    parts = []
    for cm in robot.collision_meshes[link]:
        m = trimesh.load(cm.path, force="mesh")
        m.apply_scale(cm.scale)
        m.apply_transform(cm.T_link_mesh)
        parts.append(m)
    m = trimesh.util.concatenate(parts)
    m.merge_vertices()
    return m


#: bump when what :func:`link_hulls` stores changes
HULL_VERSION = 1


@lru_cache(maxsize=4)
def link_hulls(robot: RobotDescription) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each collision link's convex hull in its link frame: ``{link: (vertices (V,3), faces
    (F,3) int, outward unit face normals (F,3))}``, from trimesh, cached on disk keyed by the mesh
    files' content (loading and hulling the meshes is most of a checker's start-up)."""
    from elmp.cache import digest, load_npz, save_npz

    links = list(robot.collision_links)
    path = os.path.join(cache_dir(), f"hulls-{robot.name}-{digest(HULL_VERSION, _mesh_hash(robot), links)}.npz")
    z = load_npz(path)
    if z is None:
        z = {}
        for i, name in enumerate(links):
            hull = load_link_mesh(robot, name).convex_hull
            z[f"v{i}"] = np.asarray(hull.vertices, dtype=np.float64)
            z[f"f{i}"] = np.asarray(hull.faces, dtype=np.int64)
            z[f"n{i}"] = np.asarray(hull.face_normals, dtype=np.float64)
        save_npz(path, z)
    return {name: (z[f"v{i}"], z[f"f{i}"], z[f"n{i}"]) for i, name in enumerate(links)}


def _hull_planes(hull) -> tuple[np.ndarray, np.ndarray]:
    n = hull.face_normals
    d = np.einsum("ij,ij->i", n, hull.triangles[:, 0])
    return n, d


def _inside_distance(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Distance to the boundary of a convex polytope {x : n·x <= d}; positive inside."""
    return (offsets[None] - points @ normals.T).min(axis=1)


def fit_link_spheres(mesh, params: FitParams = FitParams()) -> np.ndarray:
    """Spheres (n,4) [x,y,z,r] in the mesh frame covering the mesh surface up to params.tolerance."""
    import trimesh

    rng = np.random.default_rng(params.seed)
    hull = mesh.convex_hull
    normals, offsets = _hull_planes(hull)
    targets = np.concatenate(
        [
            trimesh.sample.sample_surface(mesh, params.n_targets, seed=params.seed)[0],
            trimesh.sample.sample_surface(hull, params.n_targets // 2, seed=params.seed + 1)[0],
        ]
    )
    lo, hi = hull.bounds
    cand = []
    while sum(len(c) for c in cand) < params.n_candidates:
        p = rng.uniform(lo, hi, size=(4 * params.n_candidates, 3))
        cand.append(p[_inside_distance(p, normals, offsets) > 0.002])
    cand = np.concatenate(cand)[: params.n_candidates]
    d_in = _inside_distance(cand, normals, offsets)
    prot = np.asarray(params.protrusions)
    radii = (d_in[:, None] + prot[None, :]).reshape(-1)  # candidate c, protrusion level k
    centre_idx = np.repeat(np.arange(len(cand)), len(prot))
    prot_rank = np.tile(np.arange(len(prot)), len(cand))
    for round_ in range(params.refine_rounds):
        spheres = _greedy_cover(targets, cand, centre_idx, radii, prot_rank, params.tolerance)
        # verify on fresh samples; uncovered ones join the targets and the cover is solved again
        fresh = trimesh.sample.sample_surface(mesh, 4 * params.n_targets, seed=params.seed + 100 + round_)[0]
        gap = _union_gap(fresh, spheres)
        if gap.max() <= params.verify - 0.0005:
            return spheres
        targets = np.concatenate([targets, fresh[gap > params.tolerance]])
    return spheres


def _union_gap(points: np.ndarray, spheres: np.ndarray) -> np.ndarray:
    """Distance (N,) of each point to the union of spheres (<= 0 inside)."""
    return (np.linalg.norm(points[:, None] - spheres[None, :, :3], axis=-1) - spheres[None, :, 3]).min(axis=1)


def _greedy_cover(targets, cand, centre_idx, radii, prot_rank, tol) -> np.ndarray:
    dist = np.linalg.norm(targets[None, :, :] - cand[:, None, :], axis=-1)  # (C, T)
    covers = dist[centre_idx] - radii[:, None] <= tol  # (C*P, T)
    uncovered = np.ones(len(targets), dtype=bool)
    chosen: list[int] = []
    while uncovered.any():
        gain = covers[:, uncovered].sum(axis=1).astype(np.float64)
        best = int(np.argmax(gain - 1e-3 * prot_rank))
        if gain[best] == 0:
            raise RuntimeError("sphere fit cannot cover the mesh; raise the protrusion ladder")
        chosen.append(best)
        uncovered &= ~covers[best]
    # prune spheres whose samples are all covered by the others
    for i in sorted(chosen, key=lambda j: covers[j].sum()):
        others = [j for j in chosen if j != i]
        if others and covers[others].any(axis=0).all():
            chosen = others
    return np.concatenate([cand[centre_idx[chosen]], radii[chosen, None]], axis=1)


def coverage_error(mesh, spheres: np.ndarray, n: int = 20000, seed: int = 123) -> float:
    """Largest distance (m) of a fresh mesh-surface sample to the union of spheres (0 if inside)."""
    import trimesh

    pts = trimesh.sample.sample_surface(mesh, n, seed=seed)[0]
    return float(max(_union_gap(pts, spheres).max(), 0.0))


@dataclass(frozen=True, eq=False)
class SphereModel:
    """The robot's spheres, in the frames of their links.

    link (M,) index into ``links``; frame (M,) index into the robot's frames; centres (M,3) in
    the link frame; radii (M,); self_pairs (P,2) sphere index pairs checked for self-collision;
    link_pairs: the link name pairs those come from.
    """

    links: tuple[str, ...]
    link: np.ndarray
    frame: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    self_pairs: np.ndarray
    link_pairs: tuple[tuple[str, str], ...]
    coverage: dict  # link -> verified coverage error (m)

    @property
    def count(self) -> int:
        return len(self.radii)

    def spheres_of(self, link: str) -> np.ndarray:
        m = self.link == self.links.index(link)
        return np.concatenate([self.centres[m], self.radii[m, None]], axis=1)

    def tool_pairs_links(self, robot: RobotDescription) -> np.ndarray:
        """Sphere indices (Q,) of links a held tool may collide with (not hand, fingers, link7/8)."""
        allowed = set(robot.tool_allowed_links)
        return np.array([i for i in range(self.count) if self.links[self.link[i]] not in allowed], dtype=np.int64)

    def static_mask(self, robot: RobotDescription) -> np.ndarray:
        """(M,) bool: spheres of the robot's static links (:attr:`RobotDescription.static_links`,
        the fixed base), which are left out of environment checks (not of self-collision)."""
        static = set(robot.static_links)
        return np.array([self.links[k] in static for k in self.link], dtype=bool).reshape(-1)


def _mesh_hash(robot: RobotDescription) -> str:
    h = hashlib.sha256()
    for link in robot.collision_links:
        for cm in robot.collision_meshes[link]:
            with open(cm.path, "rb") as f:
                h.update(f.read())
            h.update(np.asarray(cm.T_link_mesh).tobytes())
    return h.hexdigest()[:16]


def _link_pair_stats(robot, links, link, frame, centres, radii, n_configs, seed):
    """Per link pair (L,L): min sphere distance over n random configs, the fraction of those
    configs in which the pair's spheres overlap, and the distance at the neutral configuration."""
    import torch

    from elmp.robot.kinematics import Kinematics

    kin = Kinematics(robot, torch.float64)
    rng = np.random.default_rng(seed)
    L = len(links)
    li = torch.as_tensor(link)
    onehot = torch.nn.functional.one_hot(li, L).double()  # (M,L)
    qs = [robot.neutral[None]] + [
        rng.uniform(robot.lower, robot.upper, size=(500, robot.dof)) for _ in range(max(1, n_configs // 500))
    ]
    per_cfg = []
    for q in qs:
        T = kin(torch.as_tensor(q))[:, torch.as_tensor(frame)]  # (B,M,4,4)
        c = (T[..., :3, :3] @ torch.as_tensor(centres)[None, :, :, None])[..., 0] + T[..., :3, 3]
        r = torch.as_tensor(radii)
        d = torch.cdist(c, c) - r[None, :, None] - r[None, None, :]  # (B,M,M)
        # min over the spheres of each link pair: mask non-members with +inf
        big = torch.where(onehot.T[None, :, :, None] > 0, d[:, None], torch.full_like(d[:, None], np.inf))
        d_la = big.amin(2)  # (B,L,M): min over spheres of link a
        big2 = torch.where(
            onehot.T[None, None, :, :] > 0, d_la[:, :, None, :], torch.full_like(d_la[:, :, None], np.inf)
        )
        per_cfg.append(big2.amin(-1))  # (B,L,L)
    neutral = per_cfg[0][0].numpy()
    rand = torch.cat(per_cfg[1:]).numpy()
    return rand.min(0), (rand < 0).mean(0), neutral


def build_sphere_model(
    robot: RobotDescription,
    params: FitParams = FitParams(),
    n_configs: int = 5000,
    pair_margin: float = 0.01,
) -> SphereModel:
    links = robot.collision_links
    per_link = {}
    coverage = {}
    for name in links:
        mesh = load_link_mesh(robot, name)
        s = fit_link_spheres(mesh, params)
        per_link[name] = s
        coverage[name] = coverage_error(mesh, s)
    link = np.concatenate([np.full(len(per_link[n]), i) for i, n in enumerate(links)])
    frame = np.array([robot.frame_index(links[i]) for i in link])
    allsph = np.concatenate([per_link[n] for n in links])
    centres, radii = allsph[:, :3], allsph[:, 3]
    dmin, overlap, neutral = _link_pair_stats(robot, links, link, frame, centres, radii, n_configs, params.seed)
    link_pairs = []
    for a in range(len(links)):
        for b in range(a + 1, len(links)):
            if robot.adjacent(links[a], links[b]):
                continue
            if dmin[a, b] >= pair_margin:  # never come close: cannot collide
                continue
            if neutral[a, b] < 0 or overlap[a, b] >= 0.95:  # "default"/"always" contact of the spheres
                continue
            link_pairs.append((links[a], links[b]))
    pairs = [
        (i, j)
        for (la, lb) in link_pairs
        for i in np.flatnonzero(link == links.index(la))
        for j in np.flatnonzero(link == links.index(lb))
    ]
    return SphereModel(
        links,
        link,
        frame,
        centres,
        radii,
        np.asarray(pairs, dtype=np.int64).reshape(-1, 2),
        tuple(link_pairs),
        coverage,
    )


def _to_json(m: SphereModel) -> dict:
    return {
        "links": list(m.links),
        "link": m.link.tolist(),
        "frame": m.frame.tolist(),
        "centres": m.centres.tolist(),
        "radii": m.radii.tolist(),
        "self_pairs": m.self_pairs.tolist(),
        "link_pairs": [list(p) for p in m.link_pairs],
        "coverage": m.coverage,
    }


def _from_json(d: dict) -> SphereModel:
    return SphereModel(
        tuple(d["links"]),
        np.asarray(d["link"]),
        np.asarray(d["frame"]),
        np.asarray(d["centres"]),
        np.asarray(d["radii"]),
        np.asarray(d["self_pairs"], dtype=np.int64).reshape(-1, 2),
        tuple(tuple(p) for p in d["link_pairs"]),
        dict(d["coverage"]),
    )


@lru_cache(maxsize=4)
def sphere_model(robot: RobotDescription, params: FitParams = FitParams()) -> SphereModel:
    """The fitted sphere model of ``robot`` (cached in memory and on disk)."""
    key = hashlib.sha256(
        json.dumps([FIT_VERSION, _mesh_hash(robot), robot.name, params.__dict__], sort_keys=True).encode()
    ).hexdigest()[:20]
    path = os.path.join(cache_dir(), f"spheres-{robot.name}-{key}.json")
    cached = load_json(path)
    if cached is not None:
        return _from_json(cached)
    model = build_sphere_model(robot, params)
    save_json(path, _to_json(model))
    return model
