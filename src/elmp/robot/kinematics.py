"""Batched, differentiable forward kinematics of a compiled :class:`RobotDescription`.

``Kinematics(robot).forward(q)`` maps ``q (B, dof)`` to ``T_world_frame (B, F, 4, 4)`` for every
frame of the description (all links, the flange, the TCP), in float32 or float64 on any device.
It walks the frame list once: per frame one batched (B,4,4) product with a precomputed fixed
origin and a closed-form joint transform. It is tested against pytorch-kinematics and pybullet.
"""

from __future__ import annotations

import torch

from elmp.robot.description import FIXED, PRISMATIC, REVOLUTE, RobotDescription


class Kinematics:
    def __init__(self, robot: RobotDescription, dtype: torch.dtype = torch.float32, device="cpu"):
        self.robot = robot
        self.dtype = dtype
        self.device = torch.device(device)
        # a copy: the description is shared and must never change
        self.origin = torch.tensor(robot.origin, dtype=dtype, device=self.device)  # (F,4,4)
        self.axis = torch.tensor(robot.axis, dtype=dtype, device=self.device)  # (F,3)
        self.lower = torch.as_tensor(robot.lower, dtype=dtype, device=self.device)
        self.upper = torch.as_tensor(robot.upper, dtype=dtype, device=self.device)
        # Joint transforms that do not depend on q are folded into the origin once.
        self._static = []
        for i, jt in enumerate(robot.joint_type):
            if jt != FIXED and robot.joint_index[i] < 0:
                J = self._joint_transform(i, torch.full((1,), robot.fixed_value[i], dtype=dtype, device=self.device))
                self.origin[i] = self.origin[i] @ J[0]
            self._static.append(jt == FIXED or robot.joint_index[i] < 0)
        self._moving = [i for i, st in enumerate(self._static) if not st]
        self._moving_joint = [robot.joint_index[i] for i in self._moving]
        self._pre = self._precompute_joints(self._moving)
        self._moving_origin = self.origin[self._moving]
        self._slot = [self._moving.index(i) if i in self._moving else -1 for i in range(len(self._static))]

    @property
    def frame_names(self) -> tuple[str, ...]:
        return self.robot.frame_names

    def to(self, dtype: torch.dtype | None = None, device=None) -> Kinematics:
        return Kinematics(self.robot, dtype or self.dtype, device or self.device)

    def _joint_transform(self, i: int, theta: torch.Tensor) -> torch.Tensor:
        """(B,) joint value -> (B,4,4) joint transform of frame i (used once, for held joints)."""
        return self._joint_transforms(theta[:, None], [i])[:, 0]

    def _precompute_joints(self, frames: list[int]) -> dict:
        a = self.axis[frames]  # (A,3)
        A = len(frames)
        K = a.new_zeros(A, 3, 3)
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
        K = K - K.transpose(1, 2)
        types = torch.tensor([self.robot.joint_type[i] for i in frames], device=self.device)
        rev = (types == REVOLUTE).to(self.dtype)
        pri = (types == PRISMATIC).to(self.dtype)
        eye = torch.eye(3, dtype=self.dtype, device=self.device).expand(A, 3, 3)
        return {
            "K": K * rev[:, None, None],
            "KK": (K @ K) * rev[:, None, None],
            "eye": eye,
            "pri_axis": a * pri[:, None],
            "bottom": torch.tensor([0.0, 0, 0, 1], dtype=self.dtype, device=self.device).expand(A, 1, 4),
        }

    def _joint_transforms(self, theta: torch.Tensor, frames: list[int], pre: dict | None = None) -> torch.Tensor:
        """theta (B, A) values of the joints of ``frames`` (A) -> (B, A, 4, 4), all at once.

        Revolute: Rodrigues R = I + sin(θ) K + (1 − cos θ) K² (exact for any unit axis);
        prismatic: translation θ·axis."""
        pre = pre or self._precompute_joints(frames)
        B, A = theta.shape
        c, s = torch.cos(theta)[..., None, None], torch.sin(theta)[..., None, None]
        R = pre["eye"] + s * pre["K"] + (1 - c) * pre["KK"]  # (B,A,3,3)
        t = theta[..., None] * pre["pri_axis"]  # (B,A,3)
        top = torch.cat([R, t[..., None]], dim=-1)  # (B,A,3,4)
        return torch.cat([top, pre["bottom"].expand(B, A, 1, 4)], dim=-2)

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """q (B, dof) -> T_world_frame (B, F, 4, 4)."""
        if q.dim() != 2 or q.shape[1] != self.robot.dof:
            raise ValueError(f"q must be (B, {self.robot.dof}), got {tuple(q.shape)}")
        q = q.to(self.dtype)
        B = q.shape[0]
        # local transforms of all actuated frames in one batched product: origin @ J(q)
        J = self._joint_transforms(q[:, self._moving_joint], self._moving, self._pre)
        local = self._moving_origin @ J
        frames: list[torch.Tensor] = []
        for i, p in enumerate(self.robot.parent):
            k = self._slot[i]
            L = self.origin[i] if k < 0 else local[:, k]
            frames.append(L.expand(B, 4, 4) if p < 0 else frames[p] @ L)
        return torch.stack(frames, dim=1)

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        return self.forward(q)

    def frame(self, q: torch.Tensor, name: str) -> torch.Tensor:
        """q (B, dof) -> T_world_name (B, 4, 4)."""
        return self.forward(q)[:, self.robot.frame_index(name)]

    def clamp(self, q: torch.Tensor) -> torch.Tensor:
        """Clamp joint values to the limits (differentiable inside the limits)."""
        return torch.maximum(torch.minimum(q, self.upper.to(q.dtype)), self.lower.to(q.dtype))


__all__ = ["Kinematics", "FIXED", "REVOLUTE", "PRISMATIC"]
