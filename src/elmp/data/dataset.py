"""Behaviour-cloning samples from an expert file, observations built on the fly.

One sample is one step t of one stored trajectory:

- ``points`` (N, 4) float32: xyz + class (0 robot+tool at q_t, 1 scene, 2 gripper+tool at the
  target), N = the preset's n_robot + n_scene + n_target;
- ``q`` (dof,), ``q_norm`` (q mapped to [−1, 1] by the joint limits), ``target`` (12,) =
  target position + row-major rotation, ``delta`` = q_{t+1} − q_t, ``q_next``.

Robot points are fixed in link frames and moved by FK (the numba chain of the planning checker:
microseconds); scene, tool and target points are sampled once per problem from a seed derived
from (dataset seed, trajectory index) and cached, so the dataset is deterministic under its seed
and the same whatever the number of loader workers.
"""

from __future__ import annotations

import json
from collections import OrderedDict

import numpy as np
import torch

from elmp.presets import ObservationPreset, get_preset

ROBOT, SCENE, TARGET = 0, 1, 2


class ExpertDataset(torch.utils.data.Dataset):
    def __init__(
        self, path: str, preset: str | ObservationPreset = "cpu", seed: int = 0, cache_size: int | None = None
    ):
        """``cache_size``: how many trajectories' static clouds to keep (None: all; the cpu preset
        needs ~30 KB per trajectory, so 20K trajectories fit in ~0.6 GB per loader worker)."""
        import h5py

        from elmp.robot.description import panda
        from elmp.robot.model import RobotModel

        self.obs = preset if isinstance(preset, ObservationPreset) else get_preset(preset).observation
        self.seed = int(seed)
        self.path = path
        with h5py.File(path, "r") as f:
            self.trajectories = f["trajectories"][:].astype(np.float64)  # (K, T, dof)
            self._json = f["problem_json"][:].tobytes()
            self._offsets = f["problem_offsets"][:]
            self.problem_ids = [s.decode() if isinstance(s, bytes) else s for s in f["problem_id"][:]]
        self.K, self.T, self.dof = self.trajectories.shape
        self.robot = panda()
        model = RobotModel(self.robot, torch.float64)
        surf = model.surface
        self._robot_sel = {}
        for n in {self.obs.n_robot, self.obs.n_robot - self.obs.n_tool}:
            local, fidx = surf._selection(n, surf.links)
            self._robot_sel[n] = (local.numpy(), fidx.numpy())
        self._gripper_tcp = surf.gripper_points_tcp(self.obs.n_target)
        from elmp.experts.checker import _kin_arrays

        self._kin = _kin_arrays(self.robot)
        self._tcp = self.robot.frame_index(self.robot.tcp)
        self._lo, self._hi = self.robot.lower, self.robot.upper
        self._cache: OrderedDict = OrderedDict()
        self._cache_size = cache_size

    def __len__(self) -> int:
        return self.K * (self.T - 1)

    def problem(self, k: int):
        from elmp.types import Problem

        return Problem.from_dict(json.loads(self._json[self._offsets[k] : self._offsets[k + 1]].decode("utf-8")))

    def _static(self, k: int):
        """Per-trajectory constants: scene points, tool points (TCP frame), target cloud and pose."""
        if k in self._cache:
            self._cache.move_to_end(k)
            return self._cache[k]
        p = self.problem(k)
        rng = np.random.default_rng([self.seed, k])
        scene = p.scene.sample_surface(self.obs.n_scene, rng) if p.scene.obstacles else np.zeros((self.obs.n_scene, 3))
        T = p.target.matrix
        if p.tool is not None:
            tool_tcp = p.tool.surface_points(self.obs.n_tool, seed=int(rng.integers(2**31)))
            n_tool_target = max(1, self.obs.n_target // 4)
            target_local = np.concatenate(
                [self._gripper_tcp[: self.obs.n_target - n_tool_target], tool_tcp[:n_tool_target]]
            )
        else:
            tool_tcp = None
            target_local = self._gripper_tcp
        target_pts = target_local @ T[:3, :3].T + T[:3, 3]
        pose = np.concatenate([T[:3, 3], T[:3, :3].reshape(-1)])
        out = (scene.astype(np.float32), tool_tcp, target_pts.astype(np.float32), pose.astype(np.float32))
        self._cache[k] = out
        if self._cache_size is not None and len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return out

    def robot_points(self, q: np.ndarray, tool_tcp) -> np.ndarray:
        """Robot (+ tool) surface points (n_robot, 3) at configuration q, via FK."""
        from elmp.experts.checker import _fk

        F = _fk(np.ascontiguousarray(q, dtype=np.float64), *self._kin)
        n_robot = self.obs.n_robot - (0 if tool_tcp is None else self.obs.n_tool)
        local, fidx = self._robot_sel[n_robot]
        R = F[fidx, :3, :3]
        pts = np.einsum("nij,nj->ni", R, local) + F[fidx, :3, 3]
        if tool_tcp is not None:
            Tt = F[self._tcp]
            pts = np.concatenate([pts, tool_tcp @ Tt[:3, :3].T + Tt[:3, 3]])
        return pts

    def __getitem__(self, idx: int) -> dict:
        if idx < 0 or idx >= len(self):
            raise IndexError(idx)
        k, t = divmod(int(idx), self.T - 1)
        traj = self.trajectories[k]
        q, q_next = traj[t], traj[t + 1]
        scene, tool_tcp, target_pts, pose = self._static(k)
        robot_pts = self.robot_points(q, tool_tcp)
        points = np.concatenate(
            [
                np.concatenate([robot_pts, np.full((len(robot_pts), 1), ROBOT)], 1),
                np.concatenate([scene, np.full((len(scene), 1), SCENE)], 1),
                np.concatenate([target_pts, np.full((len(target_pts), 1), TARGET)], 1),
            ]
        ).astype(np.float32)
        return {
            "points": torch.from_numpy(points),
            "q": torch.from_numpy(q.astype(np.float32)),
            "q_norm": torch.from_numpy((2 * (q - self._lo) / (self._hi - self._lo) - 1).astype(np.float32)),
            "target": torch.from_numpy(pose),
            "delta": torch.from_numpy((q_next - q).astype(np.float32)),
            "q_next": torch.from_numpy(q_next.astype(np.float32)),
            "trajectory": k,
            "step": t,
        }
