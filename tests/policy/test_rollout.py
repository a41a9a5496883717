"""The closed-loop rollout's final approach (homing): a network that never moves reaches a target
within the homing radius, and only within it."""

import numpy as np
import pytest
import torch
from torch import nn

from elmp.errors import InputError
from elmp.policy.config import HomingConfig
from elmp.policy.observation import ObservationBuilder
from elmp.policy.presets import get_preset
from elmp.policy.rollout import rollout
from elmp.types import Problem

Q_GOAL = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])


class StillNet(nn.Module):
    """A 'network' whose every step is zero."""

    def __init__(self):
        super().__init__()
        self.register_buffer("action_scale", torch.full((7,), 0.05))

    def forward(self, obs):
        return torch.zeros_like(obs["q_norm"])


def _problem(start, model):
    from elmp.geometry.transforms import matrix_to_quat_np

    T = model.tcp(model.frames(torch.as_tensor(Q_GOAL[None], dtype=model.dtype))).numpy()[0]
    return Problem.from_dict({
        "id": "home-0", "env": "tabletop", "scene": {"obstacles": []}, "tool": None, "start": list(start),
        "target": {"position": T[:3, 3].tolist(), "quaternion": matrix_to_quat_np(T[:3, :3]).tolist()},
        "goal_configuration": list(Q_GOAL),
    })  # fmt: skip


@pytest.fixture(scope="module")
def builder(model):
    return ObservationBuilder(model, get_preset("tiny").observation, goal_q=True)


def _tcp_distance(model, a, b):
    T = model.tcp(model.frames(torch.as_tensor(np.stack([a, b]), dtype=model.dtype))).numpy()
    return float(np.linalg.norm(T[0, :3, 3] - T[1, :3, 3]))


def test_homing_reaches_a_target_within_its_radius_and_only_there(model, builder):
    near = Q_GOAL + np.array([0.02, -0.02, 0.0, 0.03, 0.0, 0.0, 0.0])
    far = Q_GOAL + np.array([0.3, -0.2, 0.0, 0.3, 0.0, 0.0, 0.0])
    assert _tcp_distance(model, near, Q_GOAL) < 0.03 < _tcp_distance(model, far, Q_GOAL)
    problems = [_problem(near, model), _problem(far, model)]
    net = StillNet().to(model.dtype)
    plain = rollout(net, builder, problems, max_steps=20)
    assert not plain.reached.any()
    homed = rollout(net, builder, problems, max_steps=20, homing=HomingConfig(radius=0.03, max_step=0.01))
    assert homed.reached.tolist() == [True, False]
    steps = np.abs(np.diff(homed.configurations[0], axis=0))
    assert (steps <= 0.01 + 1e-12).all() and len(steps) >= 2  # at most max_step per joint and step
    np.testing.assert_array_equal(homed.configurations[1], plain.configurations[1])  # outside: the network's


@pytest.mark.parametrize(
    "kw, field", [({"radius": -1.0}, "homing.radius"), ({"max_step": float("nan")}, "homing.max_step")]
)
def test_bad_homing_names_the_field(kw, field):
    with pytest.raises(InputError) as e:
        HomingConfig(**kw)
    assert e.value.field == field


def test_a_pinned_rollout_stops_and_one_near_its_target_does_not(model, builder):
    """``stall``: the row that never moves, far from its target, stops after the window (not
    reached; its path the first steps of the full one); the row homing in near its target, slow
    as it is, reaches exactly as without the stop."""
    near = Q_GOAL + np.array([0.02, -0.02, 0.0, 0.03, 0.0, 0.0, 0.0])
    far = Q_GOAL + np.array([0.3, -0.2, 0.0, 0.3, 0.0, 0.0, 0.0])
    assert _tcp_distance(model, far, Q_GOAL) > 0.05
    problems = [_problem(near, model), _problem(far, model)]
    net = StillNet().to(model.dtype)
    homing = HomingConfig(radius=0.03, max_step=0.0005)  # slower than the stall's 0.01 rad in 8 steps
    full = rollout(net, builder, problems, max_steps=60, homing=homing)
    cut = rollout(net, builder, problems, max_steps=60, homing=homing, stall=(8, 0.01, 0.05))
    assert full.reached.tolist() == cut.reached.tolist() == [True, False]
    np.testing.assert_array_equal(cut.configurations[0], full.configurations[0])
    assert len(full.configurations[1]) == 61 and len(cut.configurations[1]) == 9  # the start + 8 steps
    np.testing.assert_array_equal(cut.configurations[1], full.configurations[1][:9])
