"""The one policy step (elmp.policy.step.PolicyStep): homing, clamp and projection in that order,
each exactly as specified, and the network's Δq differentiable through the clamp."""

import types

import numpy as np
import torch

from elmp.policy.config import HomingConfig
from elmp.policy.step import PolicyStep, home

DOF = 3
LOWER = torch.tensor([-1.0, -1.0, -1.0], dtype=torch.float64)
UPPER = torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64)


class _Linear:
    """A stand-in Policy: Δq = A q (so that its step is known exactly)."""

    def __init__(self, A):
        self.A = A
        self.model = types.SimpleNamespace(lower=LOWER, upper=UPPER, dtype=torch.float64)

    def step(self, q, frames, ctx, rows=None):
        return q @ self.A.T


class _Shift:
    """A stand-in projection: moves every row it is given by +0.01 on joint 0."""

    def project(self, q, rows=None):
        return q + torch.tensor([0.01, 0.0, 0.0], dtype=q.dtype)


def test_clamp_holds_the_joint_limits_and_passes_what_is_inside():
    s = PolicyStep(_Linear(torch.eye(DOF, dtype=torch.float64)))
    q = torch.tensor([[0.9, 0.0, -0.9], [0.1, 0.2, 0.3]], dtype=torch.float64)
    d = torch.tensor([[0.5, 0.1, -0.5], [0.1, 0.1, 0.1]], dtype=torch.float64)
    out = s.clamp(q, d)
    assert torch.equal(out[0], torch.tensor([1.0, 0.1, -1.0], dtype=torch.float64))
    assert torch.equal(out[1], q[1] + d[1])


def test_homing_replaces_the_step_only_within_its_radius_and_bounds_it():
    goal = torch.tensor([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]], dtype=torch.float64)
    cfg = HomingConfig(radius=0.03, max_step=0.05)
    s = PolicyStep(_Linear(torch.zeros(DOF, DOF, dtype=torch.float64)), cfg, goal)
    q = torch.zeros(2, DOF, dtype=torch.float64)
    d = torch.full((2, DOF), 0.01, dtype=torch.float64)
    dist = torch.tensor([0.01, 0.05], dtype=torch.float64)  # row 0 within the radius, row 1 not
    out = s.home(d, q, dist)
    assert torch.equal(out[0], torch.full((DOF,), 0.05, dtype=torch.float64))  # straight to the goal, bounded
    assert torch.equal(out[1], d[1])
    assert torch.equal(out, home(d, q, dist, cfg, goal))
    # inactive without a goal, or at radius 0
    assert PolicyStep(_Linear(torch.eye(DOF, dtype=torch.float64)), cfg, None).homing is None
    assert PolicyStep(_Linear(torch.eye(DOF, dtype=torch.float64)), HomingConfig(radius=0.0), goal).homing is None


def test_the_step_is_homing_then_clamp_then_the_projection_of_the_given_rows():
    goal = torch.full((2, DOF), 0.95, dtype=torch.float64)
    s = PolicyStep(_Linear(torch.eye(DOF, dtype=torch.float64)), HomingConfig(radius=0.03, max_step=0.5), goal,
                   projection=_Shift())  # fmt: skip
    q = torch.tensor([[0.9, 0.9, 0.9], [0.2, 0.2, 0.2]], dtype=torch.float64)
    delta = s.delta(q, None, None)
    dist = torch.tensor([0.01, 1.0], dtype=torch.float64)
    out = s(q, delta, dist, rows=torch.tensor([1]))
    expected0 = torch.tensor([0.95, 0.95, 0.95], dtype=torch.float64)  # homed, within the limits, not projected
    expected1 = torch.clamp(q[1] + q[1], LOWER, UPPER) + torch.tensor([0.01, 0.0, 0.0], dtype=torch.float64)
    assert torch.allclose(out[0], expected0, atol=0, rtol=0)
    assert torch.allclose(out[1], expected1, atol=0, rtol=0)
    # no projection: the clamp alone
    s.projection = None
    assert torch.equal(s(q, delta, dist), s.clamp(q, s.home(delta, q, dist)))


def test_the_networks_step_is_differentiable_through_the_clamp():
    A = torch.tensor(np.random.default_rng(0).normal(size=(DOF, DOF)) * 0.1, dtype=torch.float64, requires_grad=True)
    s = PolicyStep(_Linear(A))
    q = torch.tensor([[0.1, -0.2, 0.3]], dtype=torch.float64)

    def f(A_):
        s.policy.A = A_
        return s.clamp(q, s.delta(q, None, None))

    assert torch.autograd.gradcheck(f, (A,))
