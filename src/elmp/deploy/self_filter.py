"""Robot self-filtering: drop the points of a camera cloud that lie on the robot or its held tool.

A point is the robot's when it lies within ``margin`` of the union of the robot's collision spheres
(:class:`elmp.robot.model.RobotModel`, fitted to the link collision meshes) or the tool's spheres
(:attr:`elmp.tools.tool.Tool.spheres`, TCP frame) at the configuration q the cloud was taken at:
``min_k (‖p − c_k(q)‖ − r_k) < margin``. The margin absorbs the sphere fit's tolerance, the gap
between the URDF's visual meshes (what the camera sees) and its collision meshes (what the spheres
cover), depth noise, and a small lag between the camera's and the encoder's q.

The filter cannot tell the robot from an obstacle that close to it: obstacle points within the
margin go too. The deployment loop therefore keeps the arm at least this margin away from every
point it has seen (its default safety ``collision_margin``), so approaching an obstacle never hides it.
"""

from __future__ import annotations

import numpy as np
import torch

from elmp.errors import InputError
from elmp.geometry.cloud import as_cloud

#: default margin (m) around the spheres: clean renders of the Panda lie within 5 mm of its spheres,
#: so 1.5 cm also absorbs a few mm of depth noise (``tests/deploy/test_self_filter.py``: >= 99 % of
#: the robot's points removed, >= 95 % of the scene's kept)
DEFAULT_MARGIN = 0.015
_CHUNK = 16384  # points per distance block (bounds the (chunk, S) matrix)


def as_joint_vector(q, model, where: str = "q") -> np.ndarray:
    """Validate one configuration: (dof,) finite (limits are not checked here) -> float64 (dof,)."""
    try:
        v = np.asarray(q, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise InputError(f"expected {model.robot.dof} joint values ({e})", where) from None
    if v.shape != (model.robot.dof,):
        raise InputError(f"expected {model.robot.dof} joint values, got {v.size}", where)
    bad = np.flatnonzero(~np.isfinite(v))
    if len(bad):
        raise InputError(f"joint {model.robot.joint_names[bad[0]]} is not finite ({v[bad[0]]})", f"{where}[{bad[0]}]")
    return v


class SelfFilter:
    """Removes robot (and held-tool) points from clouds, given the configuration they were seen at.

    ``model`` is a :class:`~elmp.robot.model.RobotModel` (its dtype is used); ``tool`` an
    :class:`~elmp.tools.tool.Tool` or None; ``margin`` (m) >= 0."""

    def __init__(self, model, tool=None, margin: float = DEFAULT_MARGIN):
        margin = float(margin)
        if not np.isfinite(margin) or margin < 0:
            raise InputError(f"must be finite and non-negative, got {margin}", "self_filter.margin")
        self.model, self.margin = model, margin
        self.set_tool(tool)

    def set_tool(self, tool) -> None:
        """The held tool (None: bare gripper); its spheres are in the TCP frame."""
        t = {"dtype": self.model.dtype, "device": self.model.device}
        self.tool_spheres = None if tool is None else torch.as_tensor(np.asarray(tool.spheres)[None], **t)

    @torch.no_grad()
    def spheres(self, q) -> tuple[np.ndarray, np.ndarray]:
        """World centres (S, 3) and radii (S,) of the robot's then the tool's spheres at q (dof,)."""
        qv = as_joint_vector(q, self.model)
        frames = self.model.frames(torch.as_tensor(qv[None], dtype=self.model.dtype, device=self.model.device))
        c, r = self.model.all_spheres(frames, self.tool_spheres)
        return c[0].cpu().numpy(), r[0].cpu().numpy()

    @torch.no_grad()
    def distances(self, points, q) -> np.ndarray:
        """Signed distance (N,) m of each point (N, 3) to the union of the spheres at q (negative inside)."""
        p = as_cloud(points)
        if len(p) == 0:
            return np.zeros(0)
        c, r = self.spheres(q)
        t = {"dtype": self.model.dtype, "device": self.model.device}
        C, R = torch.as_tensor(c, **t), torch.as_tensor(r, **t)
        out = np.empty(len(p))
        for i in range(0, len(p), _CHUNK):
            P = torch.as_tensor(p[i : i + _CHUNK], **t)
            out[i : i + _CHUNK] = (torch.cdist(P, C) - R).amin(1).cpu().numpy()
        return out

    @torch.no_grad()
    def mask(self, points, q) -> np.ndarray:
        """(N,) bool: True for the points to keep (farther than ``margin`` from every sphere).

        Only the points inside the spheres' bounding box (grown by the margin) are measured; the
        others are kept without computing their distance (most of a frame lies outside it)."""
        p = as_cloud(points)
        keep = np.ones(len(p), dtype=bool)
        if len(p) == 0:
            return keep
        c, r = self.spheres(q)
        real = r > 0  # tool padding rows have radius -FAR
        c, r = c[real].astype(np.float64), r[real].astype(np.float64)
        lo = (c - r[:, None]).min(0) - self.margin
        hi = (c + r[:, None]).max(0) + self.margin
        near = np.flatnonzero(np.all((p >= lo) & (p <= hi), axis=1))
        t = {"dtype": self.model.dtype, "device": self.model.device}
        C, R = torch.as_tensor(c, **t), torch.as_tensor(r, **t)
        for i in range(0, len(near), _CHUNK):
            idx = near[i : i + _CHUNK]
            d = (torch.cdist(torch.as_tensor(p[idx], **t), C) - R).amin(1).cpu().numpy()
            keep[idx] = d >= self.margin
        return keep

    def __call__(self, points, q) -> np.ndarray:
        """The points (M, 3) of ``points`` (N, 3) that are not the robot's at q."""
        p = as_cloud(points)
        return p[self.mask(p, q)]
