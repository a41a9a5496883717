"""PointNet++ set abstraction in plain PyTorch (no custom CUDA/C++ extension).

The ops follow the reference implementation's semantics (Qi et al. 2017, ``pointnet2_ops``):

- :func:`farthest_point_sample` — FPS from index 0 (``fpsample`` on CPU, a torch loop elsewhere);
- :func:`ball_query` — for each centre, the *first* ``k`` points in index order within ``radius``,
  padded by repeating the first one found (a centre with no neighbour takes its nearest point);
- :func:`group` — neighbours' coordinates relative to their centre, concatenated with their
  features;
- :class:`SetAbstraction` — group → shared MLP (1×1 convolutions as Linear layers) → max-pool;
  :class:`GlobalSetAbstraction` — one group holding every point (absolute coordinates).

Centres are passed in as indices. Observation clouds in elmp keep each segment (robot, scene,
target) in farthest-point order, so the centres are fixed prefixes of the segments
(:func:`prefix_centres`) and no FPS runs per step; ``centres=None`` falls back to FPS for clouds
that are not so ordered.

Shapes: ``xyz (B,N,3)``, ``features (B,N,C)`` (channels last), ``idx (B,S,k)`` long.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from elmp.policy.fast import ball_query_kernel as _ball_query_nb  # (torch-free: the numpy policy's too)


def farthest_point_sample(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """xyz (B,N,3) -> (B,m) indices of a farthest-point sample starting at index 0."""
    B, N, _ = xyz.shape
    if m > N:
        raise ValueError(f"cannot sample {m} of {N} points")
    if _use_fpsample(xyz):
        import fpsample

        pts = xyz.detach().to(torch.float32).numpy()
        out = np.stack([fpsample.fps_sampling(pts[b], m, start_idx=0) for b in range(B)]).astype(np.int64)
        return torch.from_numpy(out)
    idx = torch.zeros(B, m, dtype=torch.long, device=xyz.device)
    dist = torch.full((B, N), float("inf"), device=xyz.device, dtype=xyz.dtype)
    last = torch.zeros(B, dtype=torch.long, device=xyz.device)
    rows = torch.arange(B, device=xyz.device)
    for i in range(1, m):
        d = ((xyz - xyz[rows, last][:, None]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        last = dist.argmax(1)
        idx[:, i] = last
    return idx


def _use_fpsample(xyz: torch.Tensor) -> bool:
    return xyz.device.type == "cpu"


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B,N,C), idx (B,...) long -> (B,...,C)."""
    B = x.shape[0]
    flat = idx.reshape(B, -1)
    out = torch.gather(x, 1, flat[..., None].expand(-1, -1, x.shape[-1]))
    return out.reshape(*idx.shape, x.shape[-1])


def max_pool(x: torch.Tensor, dim: int) -> torch.Tensor:
    """The max of ``x`` over ``dim``. With a gradient to carry, ``max(dim)`` (its backward is an
    index scatter, far cheaper than ``amax``'s, which spreads the gradient over ties); without,
    ``amax`` (the same values; on CPU much faster than ``max`` over an inner dimension, which also
    computes the indices; ``benchmarks/bench_policy.py`` times the network)."""
    if torch.is_grad_enabled() and x.requires_grad:
        return x.max(dim).values
    return x.amax(dim)


def ball_query(centres: torch.Tensor, xyz: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """centres (B,S,3), xyz (B,N,3) -> idx (B,S,k): the first k points within ``radius`` (index
    order), padded with the first found; a centre with none takes its nearest point.

    On CPU a compiled scan that stops at the k-th neighbour (far cheaper than the dense (B,S,N)
    distance matrix, which is memory-bound); elsewhere the dense tensor version
    (:func:`ball_query_dense`). Indices carry no gradient."""
    if xyz.device.type == "cpu":
        c = centres.detach().to(torch.float32).contiguous().numpy()
        x = xyz.detach().to(torch.float32).contiguous().numpy()
        out = np.empty((*c.shape[:2], int(k)), dtype=np.int64)
        n_threads = torch.get_num_threads()
        try:
            _ball_query_nb(c, x, np.float32(radius * radius), out)
        finally:
            if torch.get_num_threads() != n_threads:
                # the first parallel launch starts numba's OpenMP pool, which sets the process's
                # OpenMP thread count (shared with torch's libgomp) to NUMBA_NUM_THREADS: torch
                # would otherwise run on all cores from the first ball query on (numba's own workers
                # follow numba.set_num_threads: elmp.runtime.set_threads sets both)
                torch.set_num_threads(n_threads)
        return torch.from_numpy(out)
    return ball_query_dense(centres, xyz, radius, k)


def ball_query_dense(centres: torch.Tensor, xyz: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """The tensor version of :func:`ball_query` (same result), for GPUs."""
    N = xyz.shape[1]
    with torch.no_grad():
        d2 = torch.cdist(centres, xyz).square_()  # (B,S,N)
        inside = d2 < radius * radius
        order = torch.arange(N, device=xyz.device, dtype=torch.int32).expand_as(d2)
        key = torch.where(inside, order, order.new_full((), N))
        kk = min(k, N)
        first = torch.topk(key, kk, dim=-1, largest=False, sorted=True).values.long()  # (B,S,kk)
        if kk < k:
            first = torch.cat([first, first.new_full((*first.shape[:-1], k - kk), N)], -1)
        head = first[..., :1]
        if bool((head == N).any()):
            head = torch.where(head == N, d2.argmin(-1, keepdim=True), head)
        return torch.where(first == N, head, first)


def group(xyz: torch.Tensor, features: torch.Tensor | None, idx: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """-> (B,S,k,3+C): neighbour xyz relative to the centre, then the neighbour features."""
    rel = gather(xyz, idx) - centres[:, :, None]
    if features is None:
        return rel
    return torch.cat([rel, gather(features, idx)], -1)


def mlp(channels: Sequence[int], last_act: bool = True, norm: str | None = None, groups: int = 16) -> nn.Sequential:
    """Linear layers ``channels[0] → … → channels[-1]`` with LeakyReLU (and GroupNorm if asked)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(channels[:-1], channels[1:])):
        layers.append(nn.Linear(a, b))
        last = i == len(channels) - 2
        if not last or last_act:
            if norm == "group":
                layers.append(nn.GroupNorm(min(groups, b), b))
            layers.append(nn.LeakyReLU(0.01))
    return nn.Sequential(*layers)


class SetAbstraction(nn.Module):
    """Ball-query grouping around centres, shared MLP on every neighbour, max-pool per centre."""

    def __init__(self, n_centres: int, radius: float, k: int, in_features: int, channels: Sequence[int]):
        super().__init__()
        self.n_centres, self.radius, self.k = int(n_centres), float(radius), int(k)
        self.mlp = mlp([3 + in_features, *channels])
        self.out_features = channels[-1]

    def forward(self, xyz: torch.Tensor, features: torch.Tensor | None, centres: torch.Tensor | None = None):
        """xyz (B,N,3), features (B,N,C) | None, centres (S,) or (B,S) indices | None (FPS)
        -> (centre xyz (B,S,3), features (B,S,channels[-1]))."""
        if centres is None:
            centres = farthest_point_sample(xyz, self.n_centres).to(xyz.device)
        if centres.dim() == 1:
            new_xyz = xyz[:, centres]
        else:
            new_xyz = gather(xyz, centres)
        idx = ball_query(new_xyz, xyz, self.radius, self.k)
        g = group(xyz, features, idx, new_xyz)  # (B,S,k,3+C)
        return new_xyz, max_pool(self.mlp(g), 2)


class GlobalSetAbstraction(nn.Module):
    """Every point in one group (absolute xyz + features) → shared MLP → max-pool: (B, channels[-1])."""

    def __init__(self, in_features: int, channels: Sequence[int]):
        super().__init__()
        self.mlp = mlp([3 + in_features, *channels])
        self.out_features = channels[-1]

    def forward(self, xyz: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        return max_pool(self.mlp(torch.cat([xyz, features], -1)), 1)


def segment_counts(segments: Sequence[int], n: int) -> np.ndarray:
    """Split n centres over segments of the given sizes: proportional to size (largest remainder),
    at least one per non-empty segment when n allows, never more than a segment holds."""
    from elmp.robot.surface import allocate

    sizes = np.asarray(segments, dtype=np.int64)
    if n > sizes.sum():
        raise ValueError(f"{n} centres from {sizes.sum()} points")
    counts = allocate(n, sizes.astype(np.float64))
    if n >= np.count_nonzero(sizes):
        for i in np.flatnonzero((counts == 0) & (sizes > 0)):
            counts[np.argmax(counts)] -= 1
            counts[i] = 1
    while (over := counts - sizes).max() > 0:  # a share larger than its segment: move the excess
        j = int(np.argmax(over))
        counts[j] = sizes[j]
        counts[int(np.argmax(np.where(counts < sizes, sizes - counts, -1)))] += over[j]
    return counts


def prefix_centres(segments: Sequence[int], n: int) -> tuple[torch.Tensor, np.ndarray]:
    """Indices (n,) of centres taken as prefixes of consecutive segments of sizes ``segments``
    (shares from :func:`segment_counts`), and the per-segment counts (the segments of the next
    level). With every segment in farthest-point order this is a farthest-point sample per
    segment, computed once instead of per step."""
    sizes = np.asarray(segments, dtype=np.int64)
    counts = segment_counts(sizes, n)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    idx = np.concatenate([s + np.arange(c) for s, c in zip(starts, counts)])
    return torch.as_tensor(idx, dtype=torch.long), counts
