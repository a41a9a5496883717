"""Batched, differentiable signed distance fields of scenes of posed primitives.

Scenes of different sizes are packed into padded tensors (:class:`PackedScenes`), one row per
scene; padding entries are masked and never count. ``scene_sdf(points, packed)`` maps
``points (B, K, 3)`` (world frame, one row of query points per scene) to ``Φ (B, K)``:
``Φ(x) = min_j φ_j(T_j⁻¹ x)`` with the exact primitive formulas

- box, half extents h:        ‖max(|x|−h, 0)‖ + min(maxᵢ(|xᵢ|−hᵢ), 0)
- cylinder, radius r, half height h: the same over (√(x₁²+x₂²)−r, |x₃|−h)
- sphere, radius r:           ‖x‖ − r

The norms are written so their gradient is finite everywhere (0 where the norm is 0), and
|∇Φ| = 1 outside every obstacle. A scene with a point cloud adds ``‖x − p(x)‖ − radius`` for the
nearest point p(x) (found by the cloud's KD-tree, without gradient; :mod:`elmp.geometry.cloud`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from elmp.geometry.primitives import FAR, Box, Cylinder, Sphere


def _safe_norm(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """‖x‖ with a zero (not NaN) gradient at x = 0."""
    n2 = (x * x).sum(dim)
    pos = n2 > 0
    return torch.where(pos, torch.where(pos, n2, torch.ones_like(n2)).sqrt(), torch.zeros_like(n2))


def box_sdf(p: torch.Tensor, half_extents: torch.Tensor) -> torch.Tensor:
    """p (..., 3) in the box frame, half_extents broadcastable (..., 3) -> (...)."""
    q = p.abs() - half_extents
    return _safe_norm(q.clamp_min(0)) + q.amax(-1).clamp_max(0)


def cylinder_sdf(p: torch.Tensor, radius: torch.Tensor, half_height: torch.Tensor) -> torch.Tensor:
    """p (..., 3) in the cylinder frame (axis z) -> (...)."""
    q = torch.stack([_safe_norm(p[..., :2]) - radius, p[..., 2].abs() - half_height], dim=-1)
    return _safe_norm(q.clamp_min(0)) + q.amax(-1).clamp_max(0)


def sphere_sdf(p: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    return _safe_norm(p) - radius


@dataclass
class PackedScenes:
    """Scenes as padded tensors. ``*_R`` are world-from-primitive rotations, ``*_c`` centres.

    box_R (B,Nb,3,3) box_c (B,Nb,3) box_h (B,Nb,3) box_mask (B,Nb)
    cyl_R (B,Nc,3,3) cyl_c (B,Nc,3) cyl_r (B,Nc) cyl_hh (B,Nc) cyl_mask (B,Nc)
    sph_c (B,Ns,3) sph_r (B,Ns) sph_mask (B,Ns)
    """

    box_R: torch.Tensor
    box_c: torch.Tensor
    box_h: torch.Tensor
    box_mask: torch.Tensor
    cyl_R: torch.Tensor
    cyl_c: torch.Tensor
    cyl_r: torch.Tensor
    cyl_hh: torch.Tensor
    cyl_mask: torch.Tensor
    sph_c: torch.Tensor
    sph_r: torch.Tensor
    sph_mask: torch.Tensor
    #: per row, the scene's PointCloud or None (``()``: no row has one)
    clouds: tuple = ()

    @property
    def batch_size(self) -> int:
        return self.box_c.shape[0]

    def _tensors(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "clouds"}

    def to(self, dtype=None, device=None) -> PackedScenes:
        out = {}
        for k, v in self._tensors().items():
            out[k] = v.to(device=device) if v.dtype == torch.bool else v.to(dtype=dtype, device=device)
        return PackedScenes(**out, clouds=self.clouds)

    def index(self, idx) -> PackedScenes:
        """Select / repeat scenes: idx is a LongTensor or slice over the batch."""
        clouds = self.clouds
        if clouds:
            rows = range(len(clouds))[idx] if isinstance(idx, slice) else torch.as_tensor(idx).reshape(-1).tolist()
            clouds = tuple(clouds[i] for i in rows)
        return PackedScenes(**{k: v[idx] for k, v in self._tensors().items()}, clouds=clouds)


def pack_scenes(
    scenes,
    dtype: torch.dtype = torch.float32,
    device="cpu",
    min_counts: tuple[int, int, int] = (1, 1, 1),
) -> PackedScenes:
    """Pack a list of Scenes (or lists of primitives) into padded tensors, one row per scene.

    Padding primitives (zero size) are dropped; ``min_counts`` pads each kind to at least that
    many columns so that every batch has the same tensor structure.
    """
    rows = [[o for o in (s.obstacles if hasattr(s, "obstacles") else s) if not o.is_padding] for s in scenes]
    B = len(rows)
    by_kind = [[[o for o in r if isinstance(o, t)] for r in rows] for t in (Box, Cylinder, Sphere)]
    nb, nc, ns = (max([len(x) for x in k] + [m]) for k, m in zip(by_kind, min_counts))
    box_R = np.tile(np.eye(3), (B, nb, 1, 1))
    box_c = np.zeros((B, nb, 3))
    box_h = np.zeros((B, nb, 3))
    box_m = np.zeros((B, nb), dtype=bool)
    cyl_R = np.tile(np.eye(3), (B, nc, 1, 1))
    cyl_c = np.zeros((B, nc, 3))
    cyl_r = np.zeros((B, nc))
    cyl_hh = np.zeros((B, nc))
    cyl_m = np.zeros((B, nc), dtype=bool)
    sph_c = np.zeros((B, ns, 3))
    sph_r = np.zeros((B, ns))
    sph_m = np.zeros((B, ns), dtype=bool)
    for b in range(B):
        for j, o in enumerate(by_kind[0][b]):
            T = o.T
            box_R[b, j], box_c[b, j], box_h[b, j], box_m[b, j] = T[:3, :3], T[:3, 3], o.half_extents, True
        for j, o in enumerate(by_kind[1][b]):
            T = o.T
            cyl_R[b, j], cyl_c[b, j], cyl_r[b, j], cyl_hh[b, j], cyl_m[b, j] = (
                T[:3, :3],
                T[:3, 3],
                o.radius,
                o.height / 2,
                True,
            )
        for j, o in enumerate(by_kind[2][b]):
            sph_c[b, j], sph_r[b, j], sph_m[b, j] = o.center, o.radius, True

    def t(x):
        return torch.as_tensor(x, device=device, dtype=torch.bool if x.dtype == bool else dtype)

    clouds = tuple(getattr(sc, "cloud", None) for sc in scenes)
    return PackedScenes(
        t(box_R),
        t(box_c),
        t(box_h),
        t(box_m),
        t(cyl_R),
        t(cyl_c),
        t(cyl_r),
        t(cyl_hh),
        t(cyl_m),
        t(sph_c),
        t(sph_r),
        t(sph_m),
        clouds if any(c is not None for c in clouds) else (),
    )


def _to_local(points: torch.Tensor, R: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """points (B,K,3), R (B,N,3,3), c (B,N,3) -> local coordinates (B,K,N,3) = Rᵀ (x − c).

    Row-vector form x Rₙ − c Rₙ, with every primitive's R side by side so that one batched
    (K,3)@(3,3N) product serves all N primitives (tiny per-primitive matmuls are slow on CPU)."""
    B, N = R.shape[:2]
    K = points.shape[1]
    M = R.permute(0, 2, 1, 3).reshape(B, 3, 3 * N)
    cR = (c[:, :, None, :] @ R)[:, :, 0]  # (B,N,3)
    return (points @ M).view(B, K, N, 3) - cR[:, None]


def primitive_distances(points: torch.Tensor, packed: PackedScenes) -> torch.Tensor:
    """Signed distance of each point to each primitive: (B,K,3) -> (B,K,Nb+Nc+Ns); padding = FAR."""
    out = []
    if packed.box_c.shape[1]:
        d = box_sdf(_to_local(points, packed.box_R, packed.box_c), packed.box_h[:, None])
        out.append(torch.where(packed.box_mask[:, None], d, torch.full_like(d, FAR)))
    if packed.cyl_c.shape[1]:
        d = cylinder_sdf(_to_local(points, packed.cyl_R, packed.cyl_c), packed.cyl_r[:, None], packed.cyl_hh[:, None])
        out.append(torch.where(packed.cyl_mask[:, None], d, torch.full_like(d, FAR)))
    if packed.sph_c.shape[1]:
        d = sphere_sdf(points[:, :, None] - packed.sph_c[:, None], packed.sph_r[:, None])
        out.append(torch.where(packed.sph_mask[:, None], d, torch.full_like(d, FAR)))
    if not out:
        return points.new_full((points.shape[0], points.shape[1], 1), FAR)
    return torch.cat(out, dim=-1)


def scene_sdf(points: torch.Tensor, packed: PackedScenes) -> torch.Tensor:
    """Φ: points (B,K,3) world frame -> (B,K) signed distance to scene b (FAR if it is empty)."""
    if points.dim() != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be (B, K, 3), got {tuple(points.shape)}")
    if points.shape[0] != packed.batch_size:
        raise ValueError(f"{points.shape[0]} point rows for {packed.batch_size} scenes")
    d = primitive_distances(points, packed).amin(dim=-1)
    if not packed.clouds:
        return d
    rows = []
    for b, cloud in enumerate(packed.clouds):
        if cloud is None:
            rows.append(d[b])
            continue
        x = points[b]
        near = torch.as_tensor(cloud.points[cloud.nearest(x.detach().cpu().numpy())], dtype=x.dtype, device=x.device)
        rows.append(torch.minimum(d[b], _safe_norm(x - near) - cloud.radius))
    return torch.stack(rows)
