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


def clearance_loss(
    model,
    q_pred: torch.Tensor,
    q_label: torch.Tensor,
    scenes,
    tool_spheres: torch.Tensor,
    margin: float,
    weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """One-sided clearance imitation: ``Σ_i relu(min(d_i(label), m) − d_i(q_pred))²`` averaged
    over the batch, ``d_i`` the signed distance of robot / tool sphere ``i`` to its scene.

    Zero wherever the prediction keeps every sphere at least as clear as the label does (or
    clear of ``margin`` ``m``), so it never pulls against the label itself: it makes the error
    of an imitated step towards an obstacle cost more than the same error away from it.
    q_pred, q_label (B,dof); scenes PackedScenes (B rows); tool_spheres (B,S,4); ``weight`` (B,)."""
    with torch.no_grad():
        d_label = model.env_distance(model.frames(q_label), scenes, tool_spheres).clamp_max(margin)
    d_pred = model.env_distance(model.frames(q_pred), scenes, tool_spheres)
    per = torch.relu(d_label - d_pred).square().sum(-1)
    return per.mean() if weight is None else (per * weight).sum() / weight.sum()
