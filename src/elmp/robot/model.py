"""The robot as the learning and planning code sees it: FK + spheres + surface points + a tool.

:class:`RobotModel` bundles, as tensors of one dtype on one device,
- the compiled FK (:class:`elmp.robot.kinematics.Kinematics`),
- the fitted sphere model (:mod:`elmp.robot.spheres`) and its self-collision pairs,
- surface points fixed in link frames (:mod:`elmp.robot.surface`),
and the batched, differentiable distance queries every stage uses: robot + tool spheres against
a packed scene SDF, and self distances (non-adjacent link pairs, tool vs the links it may hit).

Tools are batched as ``tool_spheres (B, S, 4)`` in the TCP frame (see pack_tool_spheres); padding rows
have radius ``-FAR`` so they are infinitely far from everything and need no mask.
"""

from __future__ import annotations

import weakref
from functools import cached_property, lru_cache

import numpy as np
import torch

from elmp.geometry.sdf import FAR, PackedScenes, scene_sdf
from elmp.robot.description import RobotDescription, default_robot
from elmp.robot.kinematics import Kinematics
from elmp.robot.spheres import SphereModel, sphere_model


def pack_tool_spheres(tools, dtype=torch.float32, device="cpu", pad_to: int | None = None) -> torch.Tensor:
    """list of Tool | None (B) -> (B, S, 4) [x,y,z,r] in the TCP frame; padding rows have r = -FAR.

    S = ``pad_to`` if given (e.g. MAX_TOOL_SPHERES for shapes fixed across batches), else the
    largest sphere count in this batch (at least 1)."""
    counts = [0 if t is None else len(t.spheres) for t in tools]
    S = pad_to if pad_to is not None else max(counts + [1])
    if max(counts + [0]) > S:
        raise ValueError(f"a tool has {max(counts)} spheres, more than pad_to={S}")
    out = np.zeros((len(tools), S, 4))
    out[:, :, 3] = -FAR
    for b, t in enumerate(tools):
        if t is not None:
            out[b, : counts[b]] = t.spheres
    return torch.as_tensor(out, dtype=dtype, device=device)


class RobotModel:
    def __init__(
        self,
        robot: RobotDescription | None = None,
        dtype: torch.dtype = torch.float32,
        device="cpu",
        spheres: SphereModel | None = None,
    ):
        self.robot = robot or default_robot()
        self.dtype, self.device = dtype, torch.device(device)
        self.kin = Kinematics(self.robot, dtype, device)
        self.spheres = spheres or sphere_model(self.robot)
        t = {"dtype": dtype, "device": self.device}
        self.sphere_centres = torch.as_tensor(self.spheres.centres, **t)  # (M,3) link frames
        self.sphere_radii = torch.as_tensor(self.spheres.radii, **t)  # (M,)
        self.sphere_frame = torch.as_tensor(self.spheres.frame, dtype=torch.long, device=self.device)
        self.self_pairs = torch.as_tensor(self.spheres.self_pairs, dtype=torch.long, device=self.device)
        self.tool_hit_spheres = torch.as_tensor(
            self.spheres.tool_pairs_links(self.robot), dtype=torch.long, device=self.device
        )
        self._pair_radii = self.sphere_radii[self.self_pairs[:, 0]] + self.sphere_radii[self.self_pairs[:, 1]]
        # spheres of the fixed base (panda_link0): not checked against the scene (see env_distance)
        self.static_spheres = torch.as_tensor(self.spheres.static_mask(self.robot), device=self.device)
        self._has_static = bool(self.static_spheres.any())
        self.tcp_index = self.robot.frame_index(self.robot.tcp)
        self.lower = self.kin.lower
        self.upper = self.kin.upper

    @property
    def num_robot_spheres(self) -> int:
        return len(self.sphere_radii)

    def to(self, dtype=None, device=None) -> RobotModel:
        return RobotModel(self.robot, dtype or self.dtype, device or self.device, self.spheres)

    # ------------------------------------------------------------------ kinematics
    def frames(self, q: torch.Tensor) -> torch.Tensor:
        """q (B,dof) -> T_world_frame (B,F,4,4). Without gradient on the CPU: the compiled FK
        (:func:`elmp.robot.compiled.fk_frames`, float64, then this model's dtype: cheaper per
        small batch than either tensor chain, ``reports/speed``); on other devices the compiled
        chain of :meth:`compile` if there is one; with gradient: the differentiable chain."""
        if torch.is_grad_enabled():
            return self.kin(q)
        if self.device.type == "cpu" and q.device.type == "cpu" and q.dim() == 2:
            from elmp.robot.compiled import fk_frames

            return torch.from_numpy(fk_frames(self.robot, q.detach().double().numpy())).to(self.dtype)
        fast = _COMPILED_KIN.get(self)
        return self.kin(q) if fast is None else fast(q)

    def compile(self) -> RobotModel:
        """Compile this model's FK for calls without gradient (``torch.compile``: built on first
        use, the batch dimension dynamic from the second batch size on, cached on disk by
        inductor); calls with gradient keep the eager FK. Returns the model itself."""
        if self not in _COMPILED_KIN:
            _COMPILED_KIN[self] = torch.compile(self.kin)
        return self

    def tcp(self, frames: torch.Tensor) -> torch.Tensor:
        """T_world_tcp (B,4,4) from frames (B,F,4,4)."""
        return frames[:, self.tcp_index]

    # ------------------------------------------------------------------ spheres
    def robot_sphere_centres(self, frames: torch.Tensor) -> torch.Tensor:
        """frames (B,F,4,4) -> world centres of the robot spheres (B,M,3)."""
        T = frames[:, self.sphere_frame]  # (B,M,4,4)
        return (T[..., :3, :3] @ self.sphere_centres[None, :, :, None])[..., 0] + T[..., :3, 3]

    def tool_sphere_centres(self, frames: torch.Tensor, tool_spheres: torch.Tensor) -> torch.Tensor:
        """frames (B,F,4,4), tool_spheres (B,Mt,4) TCP frame -> world centres (B,Mt,3)."""
        T = self.tcp(frames)
        return tool_spheres[..., :3] @ T[:, :3, :3].transpose(1, 2) + T[:, None, :3, 3]

    def all_spheres(self, frames: torch.Tensor, tool_spheres: torch.Tensor | None = None):
        """-> centres (B, M[+Mt], 3), radii (B, M[+Mt]); robot spheres first, then the tool's."""
        c = self.robot_sphere_centres(frames)
        r = self.sphere_radii.expand(c.shape[0], -1)
        if tool_spheres is None:
            return c, r
        return torch.cat([c, self.tool_sphere_centres(frames, tool_spheres)], 1), torch.cat(
            [r, tool_spheres[..., 3]], 1
        )

    # ------------------------------------------------------------------ distances
    def env_distance(self, frames: torch.Tensor, scenes: PackedScenes, tool_spheres: torch.Tensor | None = None):
        """Signed distance of every robot (+tool) sphere to its scene: (B, M[+Mt]).

        The spheres of the static links (:attr:`static_spheres`: the fixed base ``panda_link0``)
        read ``FAR``: the base does not move, so its contact with the scene (e.g. the stand the
        robot is mounted on) is the same for every configuration and is not a collision a motion
        can cause or avoid. They still count in :meth:`self_distance`."""
        c, r = self.all_spheres(frames, tool_spheres)
        d = scene_sdf(c, scenes) - r
        if self._has_static:
            M = self.num_robot_spheres
            d = torch.cat([d[:, :M].masked_fill(self.static_spheres, FAR), d[:, M:]], dim=1)
        return d

    def env_radii(self, radii: torch.Tensor) -> torch.Tensor:
        """Radii (B, M[+Mt]) of :meth:`all_spheres` with the static spheres' set to ``-FAR`` (so that
        any distance query built on them, e.g. a sparse hinge, leaves the fixed base out as
        :meth:`env_distance` does)."""
        if not self._has_static:
            return radii
        M = self.num_robot_spheres
        return torch.cat([radii[:, :M].masked_fill(self.static_spheres, -FAR), radii[:, M:]], dim=1)

    def self_distance(self, frames: torch.Tensor, tool_spheres: torch.Tensor | None = None):
        """Signed distances of the self-collision sphere pairs: (B, P[+Mt*Q]).

        P robot pairs (non-adjacent links that can touch), then every tool sphere against every
        sphere of a link the tool is not allowed to touch (all but link7/link8/hand/fingers)."""
        c = self.robot_sphere_centres(frames)
        # one (M,M) distance matrix per batch row, then the pairs by flat index: far cheaper on CPU
        # than gathering the pairs' centres (cdist's gradient is finite, 0 at coincident centres)
        M = c.shape[1]
        flat = self.self_pairs[:, 0] * M + self.self_pairs[:, 1]
        d = torch.cdist(c, c).flatten(1)[:, flat] - self._pair_radii
        if tool_spheres is None:
            return d
        tc = self.tool_sphere_centres(frames, tool_spheres)  # (B,S,3)
        rc = c[:, self.tool_hit_spheres]  # (B,Q,3)
        dt = torch.cdist(tc, rc) - tool_spheres[..., 3:4] - self.sphere_radii[self.tool_hit_spheres]
        return torch.cat([d, dt.flatten(1)], dim=1)

    @torch.no_grad()
    def collision_free(
        self,
        q: torch.Tensor,
        scenes: PackedScenes,
        tool_spheres: torch.Tensor | None = None,
        env_margin: float = 0.0,
        self_margin: float = 0.0,
    ) -> torch.Tensor:
        """Sphere-model check: (B,) bool, True where every sphere clears the scene by env_margin
        and every self pair by self_margin."""
        f = self.frames(q.to(self.dtype))
        ok = self.env_distance(f, scenes, tool_spheres).amin(1) > env_margin
        return ok & (self.self_distance(f, tool_spheres).amin(1) > self_margin)

    @cached_property
    def surface(self):
        from elmp.robot.surface import RobotSurface

        return RobotSurface(self)


#: model -> its compiled FK (beside the model, not in it: copies and pickles carry none)
_COMPILED_KIN: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def robot_model(dtype: torch.dtype = torch.float32, device: str = "cpu",
                robot: RobotDescription | None = None) -> RobotModel:  # fmt: skip
    """The :class:`RobotModel` of ``robot`` (default :func:`~elmp.robot.description.default_robot`),
    built once per (robot, dtype, device)."""
    return _robot_model(robot or default_robot(), dtype, device)


@lru_cache(maxsize=4)
def _robot_model(robot: RobotDescription, dtype: torch.dtype, device: str) -> RobotModel:
    return RobotModel(robot, dtype, device)
