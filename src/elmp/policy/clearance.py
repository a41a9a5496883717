"""Clearance projection: after each policy step, push the collision spheres out of the observed cloud.

The network proposes ``q' = q + Δq``. Its failures are mostly contacts, nearly all of the tool,
and shallow (median depth ~2 cm): the policy grazes the obstacle it moves past. The projection
moves ``q'`` by a few gradient steps on

    E(q) = Σ_i relu(margin − d_i(q))²,   d_i(q) = ‖c_i(q) − p_i‖ − r_i,

where ``c_i(q)`` are the robot's and the tool's collision-sphere centres (FK), ``r_i`` their radii
and ``p_i`` each centre's nearest point of the **scene cloud the policy observes** (found without
gradient; the gradient of ``d_i`` is the sphere's outward normal pulled back through the
kinematic Jacobian). It uses nothing the policy does not see — the same cloud, the same FK — so it
runs on a depth camera's cloud as the network does, and it is deterministic.

It is a reactive correction, not a planner: it never looks ahead, cannot get the arm out of a
dead end, and a sphere between two cloud points farther apart than its margin allows is not
seen. What it guarantees is only what is computed: a configuration it returns has moved downhill
on ``E`` (or is unchanged when every sphere already clears the cloud by ``margin``). Every result
is still verified by the mesh checker downstream.

The fixed base's spheres are left out (:meth:`RobotModel.env_radii`), as are the tool's padding
spheres (radius ``−FAR``) and rows whose scene is empty (``has_scene`` false).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch

from elmp.errors import InputError


@dataclass(frozen=True)
class ClearanceConfig:
    """``margin`` (m): the clearance each sphere should keep from the cloud; ``iterations``: gradient
    steps per policy step (0 turns the projection off); ``step``: their size (rad per m² of
    ``E``'s gradient); ``taper`` (m, 0: off): within this distance of the target position the
    TCP's margin shrinks linearly to 0 (a target may lie closer to an obstacle than ``margin``:
    near it the projection only resolves penetration)."""

    margin: float = 0.03
    iterations: int = 3
    step: float = 1.0
    taper: float = 0.0

    def __post_init__(self):
        for key in ("margin", "step", "taper"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InputError(f"must be a finite number >= 0, got {v!r}", f"clearance.{key}")
        it = self.iterations
        if isinstance(it, bool) or not isinstance(it, int) or it < 0:
            raise InputError(f"must be an integer >= 0, got {it!r}", "clearance.iterations")

    @property
    def active(self) -> bool:
        return self.iterations > 0 and self.step > 0

    def to_dict(self) -> dict:
        return asdict(self)


class CloudClearance:
    """The clearance of a batch of problems' spheres to their scene clouds, and the projection.

    Parameters
    ----------
    model : RobotModel
    scene : (B, N, 3) tensor — each problem's scene cloud (world frame).
    tool_spheres : (B, Mt, 4) tensor or None — tool spheres in the TCP frame (padding radius −FAR).
    has_scene : (B,) bool tensor or None — rows whose cloud is real (default: all); a row without
        a scene is never moved.
    config : ClearanceConfig
    target : (B, 3) tensor or None — target TCP positions (for ``config.taper``; needed when it is > 0).
    """

    def __init__(self, model, scene: torch.Tensor, tool_spheres: torch.Tensor | None = None,
                 has_scene: torch.Tensor | None = None, config: ClearanceConfig | None = None,
                 target: torch.Tensor | None = None):  # fmt: skip
        self.model = model
        self.config = config or ClearanceConfig()
        dt, dev = model.dtype, model.device
        self.scene = scene.to(dtype=dt, device=dev)
        if self.scene.dim() != 3 or self.scene.shape[-1] != 3:
            raise InputError(f"expected a (B, N, 3) cloud, got shape {tuple(self.scene.shape)}", "scene")
        B = self.scene.shape[0]
        self.tool_spheres = None if tool_spheres is None else tool_spheres.to(dtype=dt, device=dev)
        hs = torch.ones(B, dtype=torch.bool, device=dev) if has_scene is None else has_scene.to(dev).bool()
        self.has_scene = hs & (self.scene.shape[1] > 0)
        if self.config.taper > 0 and target is None:
            raise InputError("a tapered margin needs the target positions", "target")
        self.target = None if target is None else target.to(dtype=dt, device=dev).reshape(B, 3)

    def distances(self, frames: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """frames (B,F,4,4) = FK(q) -> (B, M[+Mt]) ``‖c − p‖ − r`` per sphere (differentiable in
        the frames; ``+inf``-like for left-out spheres and rows without a scene)."""
        from elmp.geometry.sdf import FAR

        pick = (lambda v: v) if rows is None else (lambda v: v.index_select(0, rows))
        scene = pick(self.scene)
        ts = None if self.tool_spheres is None else pick(self.tool_spheres)
        c, r = self.model.all_spheres(frames, ts)
        r = self.model.env_radii(r)
        if scene.shape[1] == 0:
            return torch.full_like(r, FAR)
        with torch.no_grad():
            j = torch.cdist(c.detach(), scene).argmin(-1)  # (B, M)
        p = scene.gather(1, j[..., None].expand(-1, -1, 3))
        d = (c - p).square().sum(-1).clamp_min(1e-18).sqrt() - r
        return torch.where(pick(self.has_scene)[:, None], d, torch.full_like(d, FAR))

    def margins(self, frames: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 1) the margin of each row at these frames: ``margin``, tapered near the target."""
        m = torch.full((frames.shape[0], 1), self.config.margin, dtype=frames.dtype, device=frames.device)
        if self.config.taper > 0:
            tgt = self.target if rows is None else self.target.index_select(0, rows)
            dist = (self.model.tcp(frames)[:, :3, 3].detach() - tgt).norm(dim=-1, keepdim=True)
            m = m * (dist / self.config.taper).clamp(0, 1)
        return m

    def project(self, q: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """q (B, dof) -> the projected configurations (B, dof), clamped to the joint limits (no
        gradient). Stops early once no sphere of the batch is within its margin."""
        cfg = self.config
        q = q.detach()
        if not cfg.active:
            return q
        lo, hi = self.model.lower.to(q.dtype), self.model.upper.to(q.dtype)
        for _ in range(cfg.iterations):
            with torch.enable_grad():
                qq = q.clone().requires_grad_(True)
                frames = self.model.frames(qq)
                pen = torch.relu(self.margins(frames, rows) - self.distances(frames, rows))
                if not bool((pen > 0).any()):
                    break
                (g,) = torch.autograd.grad(pen.square().sum(), qq)
            q = torch.clamp(q - cfg.step * g, lo, hi)
        return q


__all__ = ["ClearanceConfig", "CloudClearance"]
