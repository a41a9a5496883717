"""Training objectives (elmp.training.losses): the one-sided clearance term of the label loss."""

import numpy as np
import pytest
import torch

from elmp.geometry.primitives import Box
from elmp.geometry.sdf import pack_scenes
from elmp.robot.model import robot_model
from elmp.training.losses import clearance_loss


@pytest.fixture(scope="module")
def setup():
    m = robot_model(torch.float64)
    q0 = torch.as_tensor(m.robot.neutral, dtype=torch.float64)[None]
    tcp = m.tcp(m.frames(q0))[0, :3, 3].numpy()
    # a wall beyond the hand, square to the x axis
    box = Box(
        center=(float(tcp[0]) + 0.16, 0.0, float(tcp[2])),
        quaternion=(1.0, 0.0, 0.0, 0.0),
        half_extents=(0.05, 0.5, 0.5),
    )
    scenes = pack_scenes([[box]], torch.float64)
    tool = torch.zeros(1, 0, 4, dtype=torch.float64)
    return m, q0, scenes, tool


def _d(m, q, scenes, tool):
    return m.env_distance(m.frames(q), scenes, tool)


def test_zero_at_the_label_and_wherever_the_step_keeps_as_clear(setup):
    m, q0, scenes, tool = setup
    assert float(clearance_loss(m, q0, q0, scenes, tool, 0.05)) == 0.0
    # the label nearer the wall than the prediction: the prediction is at least as clear, no cost
    near = q0.clone()
    near[0, 1] += 0.15  # shoulder forward: the hand toward the wall
    assert (_d(m, near, scenes, tool).amin() < _d(m, q0, scenes, tool).amin()).item()
    assert float(clearance_loss(m, q0, near, scenes, tool, 0.05)) == 0.0


def test_the_shortfall_below_the_labels_clearance_up_to_the_margin(setup):
    """Σ_i relu(min(d_i(label), m) − d_i(pred))², computed by hand from the signed distances."""
    m, q0, scenes, tool = setup
    pred = q0.clone()
    pred[0, 1] += 0.15
    d_lab, d_pred = _d(m, q0, scenes, tool)[0], _d(m, pred, scenes, tool)[0]
    for margin in (0.02, 0.05, 0.5):
        want = float(torch.relu(d_lab.clamp_max(margin) - d_pred).square().sum())
        got = float(clearance_loss(m, pred, q0, scenes, tool, margin))
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15)
    assert float(clearance_loss(m, pred, q0, scenes, tool, 0.5)) > 0
    # a weighted batch: the weighted mean of the rows
    two = torch.cat([pred, q0]), torch.cat([q0, q0])
    sc2 = scenes.index(torch.zeros(2, dtype=torch.long))
    w = torch.tensor([3.0, 1.0], dtype=torch.float64)
    a = float(clearance_loss(m, *two, sc2, tool.expand(2, 0, 4), 0.5, w))
    assert a == pytest.approx(3 * float(clearance_loss(m, pred, q0, scenes, tool, 0.5)) / 4, rel=1e-12)


def test_its_gradient_matches_finite_differences_and_pushes_the_step_clear(setup):
    m, q0, scenes, tool = setup
    pred = q0.clone()
    pred[0, 1] += 0.15
    pred.requires_grad_(True)
    loss = clearance_loss(m, pred, q0, scenes, tool, 0.5)
    (g,) = torch.autograd.grad(loss, pred)
    h = 1e-6
    fd = np.zeros(7)
    for k in range(7):
        e = torch.zeros_like(pred)
        e[0, k] = h
        with torch.no_grad():
            fd[k] = (clearance_loss(m, pred + e, q0, scenes, tool, 0.5) - clearance_loss(m, pred - e, q0, scenes, tool,
                                                                                          0.5)) / (2 * h)  # fmt: skip
    np.testing.assert_allclose(g[0].numpy(), fd, rtol=1e-5, atol=1e-9)
    with torch.no_grad():
        stepped = pred - 0.1 * g / g.norm()
        assert _d(m, stepped, scenes, tool).amin() > _d(m, pred, scenes, tool).amin()
        assert clearance_loss(m, stepped, q0, scenes, tool, 0.5) < loss
