"""Training losses on the differentiable robot model (the paper's BC and APG objectives).

Shapes: ``B`` batch, ``dof`` joints, ``M`` robot spheres, ``S`` tool spheres (padding rows have
radius −FAR and are masked out).
"""

from __future__ import annotations

import torch

from elmp.geometry.sdf import FAR


def sphere_centres(model, q: torch.Tensor, tool_spheres: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """q (B,dof), tool_spheres (B,S,4) -> centres (B,M+S,3) and a validity mask (B,M+S)."""
    c, r = model.all_spheres(model.frames(q), tool_spheres)
    return c, r > -FAR / 2


def bc_loss(
    model,
    q: torch.Tensor,
    delta_pred: torch.Tensor,
    q_next: torch.Tensor,
    tool_spheres: torch.Tensor,
    lambda_action: float = 1.0,
    lambda_fk: float = 1.0,
    weight: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """BC loss ``λ_action ‖Δq_pred − Δq_gt‖² + λ_fk · mean_i ‖FK_i(q + Δq_pred) − FK_i(q_next)‖₂``
    over the robot + tool sphere centres (the mean over valid spheres keeps tools with more
    spheres from weighing more), both averaged over the batch.

    q, delta_pred, q_next (B,dof); tool_spheres (B,S,4); ``weight`` (B,) optional: a weighted
    average over the batch instead -> {"loss", "action", "fk"} scalars."""
    mean = (lambda x: x.mean()) if weight is None else (lambda x: (x * weight).sum() / weight.sum())
    action = mean((delta_pred - (q_next - q)).square().sum(-1))
    B = q.shape[0]
    both = torch.cat([q + delta_pred, q_next], 0)
    c, valid = sphere_centres(model, both, torch.cat([tool_spheres, tool_spheres], 0))
    err = (c[:B] - c[B:].detach()).square().sum(-1).clamp_min(1e-12).sqrt()  # (B, M+S)
    m = valid[:B].to(err.dtype)
    fk = mean((err * m).sum(-1) / m.sum(-1))
    return {"loss": lambda_action * action + lambda_fk * fk, "action": action.detach(), "fk": fk.detach()}
