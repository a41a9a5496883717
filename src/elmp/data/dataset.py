"""Behaviour-cloning data from an expert file, with observations built by the policy's own code.

One sample is one step t of one stored trajectory k. Observations are built exactly as in APG,
evaluation and deployment (:mod:`elmp.policy.observation`): the per-problem constants (scene
points, tool points, target cloud and pose, tool box and spheres) from a seed derived from
(dataset seed, k), the robot points from FK at q_t.

Two ways to read it:

- ``ds[i]`` — one sample as a dict (``points (N,4)``, ``q``, ``q_norm``, ``target (12)``,
  ``delta``, ``q_next``, ...), for inspection and small loaders;
- the training path (:func:`elmp.training.bc.train_bc`): ``ds.bank()`` stacks every problem's
  constants once (cached on disk), and batches of (k, t) are turned into observations in torch,
  batched — the robot points need FK anyway and cost microseconds per sample there.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections import OrderedDict

import numpy as np
import torch

from elmp.policy.observation import ROBOT, SCENE, TARGET, ObservationBuilder, Statics, stack_statics
from elmp.policy.presets import ObservationPreset, get_preset

__all__ = ["ExpertDataset", "ROBOT", "SCENE", "TARGET"]
BANK_VERSION = 1


def _check_expert_arrays(path, traj, offsets, n_json, ids, task_index, robot=None) -> None:
    """Refuse an expert file whose arrays disagree or hold what no expert writes: lengths that
    differ, offsets outside the problem text, a non-finite joint value, a configuration outside
    the robot's limits (InputError naming the file and the array)."""
    from elmp.errors import InputError
    from elmp.robot.description import default_robot

    robot = robot or default_robot()
    K = len(traj)
    if traj.shape[2] != robot.dof:
        raise InputError(f"{path}: trajectories have {traj.shape[2]} joints, robot {robot.name!r} {robot.dof}",
                         "trajectories")  # fmt: skip
    for name, n in (("problem_id", len(ids)), ("index", len(task_index)), ("problem_offsets", len(offsets) - 1)):
        if n != K:
            raise InputError(f"{path}: {n} entries for {K} trajectories", name)
    if len(offsets) and (offsets[0] != 0 or offsets[-1] != n_json or (np.diff(offsets) < 0).any()):
        raise InputError(f"{path}: offsets must rise from 0 to the problem text's {n_json} bytes", "problem_offsets")
    bad = ~np.isfinite(traj)
    if bad.any():
        k, t, j = np.argwhere(bad)[0]
        raise InputError(f"{path}: trajectory {k} step {t} joint {j} is {traj[k, t, j]}", "trajectories")
    lo, hi = robot.lower - 1e-6, robot.upper + 1e-6
    out = (traj < lo) | (traj > hi)
    if out.any():
        k, t, j = np.argwhere(out)[0]
        raise InputError(f"{path}: trajectory {k} step {t} joint {j} = {traj[k, t, j]:.4g} outside its limits "
                         f"[{robot.lower[j]:.4g}, {robot.upper[j]:.4g}]", "trajectories")  # fmt: skip


class ExpertDataset(torch.utils.data.Dataset):
    def __init__(
        self,
        path: str,
        preset: str | ObservationPreset = "cpu",
        seed: int = 0,
        cache_size: int | None = None,
        tool_points: bool = True,
        model=None,
        limit: int | None = None,
        goal_q: bool = False,
    ):
        """``cache_size``: how many problems' constants ``ds[i]`` keeps (None: all).
        ``tool_points=False``: the bounding-box-tool observation (no tool points).
        ``limit``: keep only the trajectories of the file's first ``limit`` tasks (task index
        < limit): nested subsets of one expert file for data-size curves. ``goal_q``: the builder
        serves goal-configuration networks (``NetworkConfig.goal_q``)."""
        import h5py

        from elmp.robot.model import RobotModel

        self.obs = preset if isinstance(preset, ObservationPreset) else get_preset(preset).observation
        self.seed, self.path, self.tool_points = int(seed), str(path), bool(tool_points)
        from elmp.errors import InputError

        if not os.path.isfile(path):
            raise InputError(f"{path} is not a file", "data")
        try:
            f = h5py.File(path, "r")
        except OSError as e:  # truncated, or not HDF5 at all
            why = str(e).splitlines()[0].split("(")[-1].rstrip(")") if str(e) else type(e).__name__
            raise InputError(f"{path} is not a readable HDF5 file ({why})", "data") from None
        with f:
            missing = [k for k in ("trajectories", "problem_json", "problem_offsets", "problem_id", "index")
                       if k not in f]  # fmt: skip
            if missing:
                raise InputError(f"{path} holds no {', '.join(map(repr, missing))} (not an elmp expert file)", "data")
            ds = f["trajectories"]
            if ds.ndim != 3 or ds.dtype.kind != "f":
                raise InputError(f"{path}: 'trajectories' must be a (K, T, dof) float array, got {ds.shape} "
                                 f"{ds.dtype}", "data")  # fmt: skip
            self.trajectories = ds[:].astype(np.float64)  # (K, T, dof)
            self._json = f["problem_json"][:].tobytes()
            self._offsets = f["problem_offsets"][:].astype(np.int64)
            self.problem_ids = [s.decode() if isinstance(s, bytes) else s for s in f["problem_id"][:]]
            task_index = f["index"][:]
        _check_expert_arrays(path, self.trajectories, self._offsets, len(self._json), self.problem_ids, task_index,
                             model.robot if model is not None else None)  # fmt: skip
        self.limit = None if limit is None else int(limit)
        if self.limit is not None:
            if self.limit < 1:
                from elmp.errors import InputError

                raise InputError(f"must be >= 1, got {limit!r}", "limit")
            rows = np.flatnonzero(task_index < self.limit)
            if not len(rows):
                from elmp.errors import InputError

                raise InputError(f"{path} holds no trajectory of its first {self.limit} tasks", "limit")
            spans = [self._json[self._offsets[k] : self._offsets[k + 1]] for k in rows]
            self.trajectories = self.trajectories[rows]
            self.problem_ids = [self.problem_ids[k] for k in rows]
            self._json = b"".join(spans)
            self._offsets = np.concatenate([[0], np.cumsum([len(b) for b in spans])]).astype(np.int64)
        self.K, self.T, self.dof = self.trajectories.shape
        self.model = model or RobotModel(dtype=torch.float32)
        self.robot = self.model.robot
        self.builder = ObservationBuilder(self.model, self.obs, self.tool_points, goal_q=goal_q)
        self._cache: OrderedDict = OrderedDict()
        self._cache_size = cache_size

    def __len__(self) -> int:
        return self.K * (self.T - 1)

    def problem(self, k: int):
        from elmp.types import Problem

        return Problem.from_dict(json.loads(self._json[self._offsets[k] : self._offsets[k + 1]].decode("utf-8")))

    def statics(self, k: int) -> Statics:
        """Problem k's constant observation parts (deterministic under the dataset seed)."""
        if k in self._cache:
            self._cache.move_to_end(k)
            return self._cache[k]
        out = self.builder.statics(self.problem(k), np.random.default_rng([self.seed, k]))
        self._cache[k] = out
        if self._cache_size is not None and len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return out

    def __getitem__(self, idx: int) -> dict:
        if idx < 0 or idx >= len(self):
            raise IndexError(idx)
        k, t = divmod(int(idx), self.T - 1)
        q = torch.as_tensor(self.trajectories[k, t][None], dtype=self.model.dtype)
        q_next = torch.as_tensor(self.trajectories[k, t + 1], dtype=self.model.dtype)
        st = stack_statics([self.statics(k)])
        with torch.no_grad():
            o = self.builder.build(q, self.model.frames(q), st)
        return {
            "points": o["points"][0].float(),
            "q": q[0].float(),
            "q_norm": o["q_norm"][0].float(),
            "target": o["pose"][0].float(),
            "tool_box": o["tool_box"][0].float(),
            "delta": (q_next - q[0]).float(),
            "q_next": q_next.float(),
            "trajectory": k,
            "step": t,
        }

    # ------------------------------------------------------------------ training path
    def _bank_key(self) -> str:
        st = os.stat(self.path)
        h = hashlib.sha1(
            json.dumps(
                [
                    os.path.abspath(self.path),
                    st.st_size,
                    st.st_mtime_ns,
                    self.obs.__dict__,
                    self.seed,
                    self.tool_points,
                    BANK_VERSION,
                    *([] if self.limit is None else [self.limit]),  # (keeps the keys of full files)
                ]  # fmt: skip
            ).encode()
        )
        return h.hexdigest()[:16]

    def bank(self, cache: bool = True, progress: bool = False) -> dict[str, torch.Tensor]:
        """Every problem's constants stacked: {field: (K, ...)} tensors, built once and (with
        ``cache``) kept in ``$ELMP_CACHE/banks`` keyed by the file, preset, seed and tool mode.
        Memory: K × (n_scene + n_tool + n_target) × 12 bytes (cpu preset: 27 KB per problem)."""
        from elmp.cache import cache_dir, load_npz, save_npz

        path = os.path.join(cache_dir("banks") if cache else "", f"{self._bank_key()}.npz")
        cached = load_npz(path) if cache else None
        if cached is not None:
            return {k: torch.from_numpy(v) for k, v in cached.items()}
        it = range(self.K)
        if progress:
            from rich.progress import track

            it = track(it, description="observation constants", total=self.K)
        rows = [self.builder.statics(self.problem(k), np.random.default_rng([self.seed, k])) for k in it]
        out = stack_statics(rows)
        if cache:
            save_npz(path, {k: v.numpy() for k, v in out.items()})
        return out
