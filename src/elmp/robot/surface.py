"""Surface points fixed in link frames, moved to the world by FK (differentiably).

Each link's collision mesh is sampled once, densely and uniformly by area, and the samples are
put in farthest-point order (``fpsample``), so that *any prefix* of a link's list is an even
spread over that link. A request for ``n`` robot points gives each link a share proportional to
its surface area (largest remainder) and takes the prefixes: no FPS runs at observation time.
The gripper (hand + fingers) points in the TCP frame serve the target cloud.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from elmp.geometry.transforms import invert_transform_np, transform_points_np

DENSE_PER_LINK = 4096


def _fps_order(points: np.ndarray, n: int) -> np.ndarray:
    import fpsample

    return points[fpsample.fps_sampling(points, min(n, len(points)), start_idx=0)]


def allocate(total: int, weights: np.ndarray) -> np.ndarray:
    """Split ``total`` into integer parts proportional to ``weights`` (largest remainder)."""
    w = np.asarray(weights, dtype=np.float64)
    raw = total * w / w.sum()
    out = np.floor(raw).astype(int)
    out[np.argsort(raw - out)[::-1][: total - out.sum()]] += 1
    return out


_DENSE: dict = {}


SURFACE_VERSION = 1  # bump when the sampling below changes


def _dense_samples(robot, links: tuple[str, ...], dense_per_link: int, seed: int):
    """FPS-ordered samples and areas per link: computed once per robot (seconds: sampling and
    FPS of every link mesh) and kept in the derived-data cache (:mod:`elmp.cache`, shipped for the
    default Panda), keyed by the meshes' content, the links, the sample count and the seed."""
    key = (robot.urdf_path, tuple(links), dense_per_link, seed)
    if key not in _DENSE:
        import os

        from elmp.cache import cache_dir, digest, load_npz, save_npz
        from elmp.robot.spheres import _mesh_hash

        path = os.path.join(
            cache_dir(),
            f"surface-{robot.name}-{digest(SURFACE_VERSION, _mesh_hash(robot), list(links), dense_per_link, seed)}.npz",
        )
        cached = load_npz(path)
        if cached is not None and all(f"local/{n}" in cached for n in links):
            local = {n: cached[f"local/{n}"] for n in links}
            area = {n: float(cached[f"area/{n}"]) for n in links}
        else:
            import trimesh

            from elmp.robot.spheres import load_link_mesh

            local, area = {}, {}
            for i, name in enumerate(links):
                mesh = load_link_mesh(robot, name)
                pts = trimesh.sample.sample_surface(mesh, 4 * dense_per_link, seed=seed + i)[0]
                local[name] = _fps_order(pts, dense_per_link)
                area[name] = float(mesh.area)
            save_npz(path, {**{f"local/{n}": local[n] for n in links},
                            **{f"area/{n}": np.array(area[n]) for n in links}})  # fmt: skip
        _DENSE[key] = (local, area)
    return _DENSE[key]


class RobotSurface:
    """Surface samples of a :class:`elmp.robot.model.RobotModel`'s links.

    ``local[link]`` (DENSE_PER_LINK, 3) in FPS order, link frame; ``area[link]`` (m²)."""

    def __init__(self, model, dense_per_link: int = DENSE_PER_LINK, seed: int = 0):
        self.model = model
        robot = model.robot
        self.links = robot.collision_links
        self.local, self.area = _dense_samples(robot, self.links, dense_per_link, seed)
        self._frame = {n: robot.frame_index(n) for n in self.links}

    @lru_cache(maxsize=16)
    def _selection(self, n: int, links: tuple[str, ...]):
        counts = allocate(n, np.array([self.area[k] for k in links]))
        pts = np.concatenate([self.local[k][:c] for k, c in zip(links, counts)])
        frames = np.concatenate([np.full(c, self._frame[k]) for k, c in zip(links, counts)])
        t = {"dtype": self.model.dtype, "device": self.model.device}
        return torch.as_tensor(pts, **t), torch.as_tensor(frames, dtype=torch.long, device=self.model.device)

    def points(self, frames: torch.Tensor, n: int, links: tuple[str, ...] | None = None) -> torch.Tensor:
        """frames (B,F,4,4) -> n robot surface points (B,n,3) in the world, differentiable."""
        local, fidx = self._selection(n, tuple(links or self.links))
        T = frames[:, fidx]  # (B,n,4,4)
        return (T[..., :3, :3] @ local[None, :, :, None])[..., 0] + T[..., :3, 3]

    @lru_cache(maxsize=8)
    def gripper_points_tcp(self, n: int) -> np.ndarray:
        """n points (n,3) of the hand and fingers in the TCP frame (fingers open)."""
        robot = self.model.robot
        q = torch.as_tensor(robot.neutral[None], dtype=torch.float64)
        from elmp.robot.kinematics import Kinematics

        F = Kinematics(robot, torch.float64)(q)[0].numpy()
        T_tcp_world = invert_transform_np(F[robot.frame_index(robot.tcp)])
        links = tuple(k for k in self.model.robot.gripper_links if k in self.local)
        counts = allocate(n, np.array([self.area[k] for k in links]))
        return np.concatenate(
            [transform_points_np(T_tcp_world @ F[self._frame[k]], self.local[k][:c]) for k, c in zip(links, counts)]
        )
