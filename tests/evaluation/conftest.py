"""Small hand-made problems shared by the verification and hybrid-planner tests."""

from __future__ import annotations

import types

import numpy as np
import pytest
import torch

Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
Q1 = Q0 + np.array([1.0, 0.2, 0.0, 0.2, 0.0, 0.0, 0.0])


def tcp_target(q) -> dict:
    """The TCP pose of configuration q as a problem's ``target``."""
    from elmp.geometry.transforms import matrix_to_quat_np
    from elmp.robot.model import robot_model

    m = robot_model(torch.float64)
    T = m.tcp(m.frames(torch.as_tensor(np.asarray(q, dtype=np.float64)[None]))).numpy()[0]
    return {"position": T[:3, 3].tolist(), "quaternion": matrix_to_quat_np(T[:3, :3]).tolist()}


def problem(obstacles=(), start=Q0, goal=Q1, pid="v-0", target=None, goal_configuration=False):
    from elmp.types import Problem

    d = {"id": pid, "env": "tabletop", "scene": {"obstacles": list(obstacles)}, "tool": None,
         "start": list(start), "target": target or tcp_target(goal)}  # fmt: skip
    if goal_configuration:
        d["goal_configuration"] = list(goal)
    return Problem.from_dict(d)


def wall_at(q, name="wall", half=0.03) -> dict:
    """A box around the TCP at configuration q (a path through q collides there)."""
    t = tcp_target(q)["position"]
    return {"type": "box", "name": name, "center": t, "quaternion": [1, 0, 0, 0], "half_extents": [half] * 3}


def line(a, b, n=20) -> np.ndarray:
    s = np.linspace(0, 1, n)[:, None]
    return (1 - s) * np.asarray(a) + s * np.asarray(b)


@pytest.fixture(scope="session")
def h():
    """Q0, Q1 and the helpers above, as one namespace."""
    return types.SimpleNamespace(Q0=Q0, Q1=Q1, tcp_target=tcp_target, problem=problem, wall_at=wall_at, line=line)
