"""The one policy step, shared by the rollout (planning, BC validation, teacher labels), APG's
differentiable rollout and closed-loop deployment:

    observation at q → network → Δq → (near the target: homing's straight step) → clamp to the
    joint limits → (the clearance projection)

:class:`PolicyStep` holds what stays fixed over a problem's steps (the policy, its joint limits,
homing and its goal, the projection); each caller keeps its own loop — what it stops on, records
or backpropagates — and calls :meth:`PolicyStep.__call__`, or its parts where it needs them apart
(APG takes the network's Δq through activation checkpointing and applies the projection
straight-through; teacher labels keep the network's own next state beside the helped one).
"""

from __future__ import annotations

import torch


def home(delta: torch.Tensor, q: torch.Tensor, dist: torch.Tensor, homing, goal: torch.Tensor) -> torch.Tensor:
    """The final approach of :class:`~elmp.policy.config.HomingConfig`: rows whose TCP is within
    ``homing.radius`` of the target (``dist`` (B,) m) step straight to ``goal`` (B, dof), at most
    ``homing.max_step`` rad per joint, instead of ``delta`` (B, dof)."""
    near = (dist < homing.radius)[:, None]
    if not bool(near.any()):
        return delta
    return torch.where(near, torch.clamp(goal.to(q.dtype) - q, -homing.max_step, homing.max_step), delta)


class PolicyStep:
    """One problem batch's policy step.

    Parameters
    ----------
    policy : elmp.policy.networks.Policy
    homing : HomingConfig, optional
        Active only with ``goal`` (B, dof): the configuration homing steps to.
    projection : optional
        An object with ``project(q, rows=None)`` (:class:`~elmp.policy.clearance.CloudClearance`),
        applied after the clamp; None: none. Callers may replace it between steps (deploy does,
        at every perception frame).
    """

    def __init__(self, policy, homing=None, goal: torch.Tensor | None = None, projection=None):
        model = policy.model
        self.policy = policy
        self.lower, self.upper = model.lower.to(model.dtype), model.upper.to(model.dtype)
        self.homing = homing if homing is not None and homing.active and goal is not None else None
        self.goal = goal if self.homing is not None else None
        self.projection = projection

    def delta(self, q: torch.Tensor, frames: torch.Tensor, ctx: dict, rows: torch.Tensor | None = None) -> torch.Tensor:
        """The network's Δq (B, dof) at q, in q's dtype (differentiable)."""
        return self.policy.step(q, frames, ctx, rows).to(q.dtype)

    def home(self, delta: torch.Tensor, q: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
        """``delta`` with homing's straight step for the rows within its radius (:func:`home`)."""
        return delta if self.homing is None else home(delta, q, dist, self.homing, self.goal)

    def clamp(self, q: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        """q + Δq clamped to the joint limits (differentiable inside them)."""
        return torch.minimum(torch.maximum(q + delta.to(q.dtype), self.lower), self.upper)

    def project(self, q: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """The projection of the rows ``rows`` of q (all: None); q unchanged without one."""
        if self.projection is None:
            return q
        if rows is None:
            return self.projection.project(q)
        return q.index_copy(0, rows, self.projection.project(q.index_select(0, rows), rows))

    def __call__(self, q: torch.Tensor, delta: torch.Tensor, dist: torch.Tensor,
                 rows: torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
        """The configuration the policy executes after ``delta`` (the network's Δq at q, B × dof;
        TCP distance to the target ``dist`` (B,)): homing, clamp, then the projection of the rows
        ``rows`` (all: None)."""
        return self.project(self.clamp(q, self.home(delta, q, dist)), rows)
