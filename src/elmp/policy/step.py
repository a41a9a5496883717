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

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # (annotations only: a numpy policy steps without torch)
    import torch


def _xp(q):
    """The array library of ``q``: numpy for arrays, torch for tensors (the step's helpers take either)."""
    if isinstance(q, np.ndarray):
        return np
    import torch

    return torch


def home(delta, q, dist, homing, goal):
    """The final approach of :class:`~elmp.policy.config.HomingConfig`: rows whose TCP is within
    ``homing.radius`` of the target (``dist`` (B,) m) step straight to ``goal`` (B, dof), at most
    ``homing.max_step`` rad per joint, instead of ``delta`` (B, dof). Tensors or numpy arrays."""
    near = (dist < homing.radius)[:, None]
    if not bool(near.any()):
        return delta
    xp = _xp(q)
    goal = goal.astype(q.dtype) if xp is np else goal.to(q.dtype)
    return xp.where(near, xp.clip(goal - q, -homing.max_step, homing.max_step), delta)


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
        self.homing = homing if homing is not None and homing.active and goal is not None else None
        self.goal = goal if self.homing is not None else None
        self.projection = projection
        self._np = None  # (lower, upper, goal) as numpy, for steps on arrays
        if isinstance(model.lower, np.ndarray):  # a numpy policy (elmp.policy.bundle): arrays only
            self.lower, self.upper = model.lower, model.upper
            self._np = (model.lower, model.upper, None if self.goal is None else np.asarray(self.goal))
        else:
            self.lower, self.upper = model.lower.to(model.dtype), model.upper.to(model.dtype)

    def delta(self, q: torch.Tensor, frames: torch.Tensor, ctx: dict, rows: torch.Tensor | None = None) -> torch.Tensor:
        """The network's Δq (B, dof) at q, in q's dtype (differentiable)."""
        return self.policy.step(q, frames, ctx, rows).to(q.dtype)

    def _limits(self, q):
        """(lower, upper, goal) in q's library (numpy arrays for an array q)."""
        if not isinstance(q, np.ndarray):
            return self.lower, self.upper, self.goal
        if self._np is None:
            both = (self.lower, self.upper, self.goal)
            self._np = tuple(None if t is None else t.detach().cpu().numpy() for t in both)
        return self._np

    def home(self, delta, q, dist):
        """``delta`` with homing's straight step for the rows within its radius (:func:`home`);
        tensors or numpy arrays."""
        return delta if self.homing is None else home(delta, q, dist, self.homing, self._limits(q)[2])

    def clamp(self, q, delta):
        """q + Δq clamped to the joint limits (differentiable inside them); tensors or numpy arrays."""
        lo, hi, _ = self._limits(q)
        xp = _xp(q)
        return xp.minimum(xp.maximum(q + (delta.astype(q.dtype) if xp is np else delta.to(q.dtype)), lo), hi)

    def project(self, q, rows=None):
        """The projection of the rows ``rows`` of q (all: None); q unchanged without one. Tensors,
        or numpy arrays (projected through tensors on the projection's device)."""
        if self.projection is None:
            return q
        if isinstance(q, np.ndarray):
            project_array = getattr(self.projection, "project_array", None)
            on_cpu = isinstance(self.lower, np.ndarray) or self.lower.device.type == "cpu"
            if project_array is not None and on_cpu:
                if rows is None:
                    return project_array(q)
                out = q.copy()
                out[rows] = project_array(q[rows], rows)
                return out
            import torch

            dev = self.lower.device  # (a projection on another device: through its tensors)
            t = self.project(torch.from_numpy(q).to(dev), None if rows is None else torch.from_numpy(rows).to(dev))
            return t.cpu().numpy()
        if rows is None:
            return self.projection.project(q)
        return q.index_copy(0, rows, self.projection.project(q.index_select(0, rows), rows))

    def __call__(self, q, delta, dist, rows=None):
        """The configuration the policy executes after ``delta`` (the network's Δq at q, B × dof;
        TCP distance to the target ``dist`` (B,)): homing, clamp, then the projection of the rows
        ``rows`` (all: None). Tensors, or numpy arrays (the rollout's)."""
        return self.project(self.clamp(q, self.home(delta, q, dist)), rows)
