"""Data-parallel training: the same ``train_*`` function on one process or under ``torchrun``.

``torchrun --nproc_per_node N -m elmp.cli train-bc …`` sets RANK / WORLD_SIZE / MASTER_ADDR;
:func:`setup` then joins the process group (gloo on CPU, NCCL on CUDA). Each rank reads its own
slice of every epoch's permutation (:class:`EpochSampler`); gradients are averaged by DDP; only
rank 0 validates, logs and writes checkpoints.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    initialised_here: bool = False

    @property
    def main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.world > 1:
            dist.barrier()

    def close(self) -> None:
        if self.initialised_here and dist.is_initialized():
            dist.destroy_process_group()


def setup(device: str = "cpu") -> Dist:
    """Join the process group described by torchrun's environment (no-op for one process)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    here = False
    if not dist.is_initialized():
        backend = "nccl" if str(device).startswith("cuda") else "gloo"
        dist.init_process_group(backend=backend, rank=rank, world_size=world)
        here = True
    return Dist(rank, world, local, here)


class EpochSampler:
    """Batches of indices for rank r: epoch e's permutation (seeded by (seed, e)), ranks take
    interleaved slices, the tail that does not fill a batch on every rank is dropped. Batches are
    addressed by a global step, so a resumed run continues exactly where the stopped one was."""

    def __init__(self, n: int, batch_size: int, seed: int, rank: int = 0, world: int = 1):
        self.n, self.bs, self.seed, self.rank, self.world = n, batch_size, seed, rank, world
        self.batches_per_epoch = (n // world) // batch_size
        if self.batches_per_epoch == 0:
            raise ValueError(f"{n} samples do not fill one batch of {batch_size} on {world} ranks")
        self._epoch, self._perm = None, None

    def batch(self, step: int) -> tuple[int, torch.Tensor]:
        """-> (epoch, indices (batch_size,)) of global step ``step``."""
        epoch, i = divmod(step, self.batches_per_epoch)
        if epoch != self._epoch:
            g = torch.Generator().manual_seed(self.seed * 100003 + epoch)
            self._perm = torch.randperm(self.n, generator=g)[self.rank :: self.world]
            self._epoch = epoch
        return epoch, self._perm[i * self.bs : (i + 1) * self.bs]


def data_parallel(net: torch.nn.Module, d: Dist, device: str):
    """-> (the module to call, whether gradients must be averaged by hand after backward).

    PointNet++ kinds are called through their forward, so DDP wraps them; the ``local`` kind is
    called through ``context`` / ``step`` (no forward for DDP to hook), so its gradients are
    averaged by :func:`average_gradients` instead."""
    if d.world <= 1:
        return net, False
    from elmp.policy.config import network_kind

    if getattr(net, "cfg", None) is not None and network_kind(net.cfg.kind).context:
        return net, True
    ids = [d.local_rank] if "cuda" in str(device) else None
    return torch.nn.parallel.DistributedDataParallel(net, device_ids=ids), False


def average_gradients(net: torch.nn.Module, d: Dist) -> None:
    """All-reduce (mean) every parameter's gradient over the ranks."""
    for p in net.parameters():
        if p.grad is not None:
            dist.all_reduce(p.grad)
            p.grad /= d.world
