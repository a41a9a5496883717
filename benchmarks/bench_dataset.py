"""BC loader throughput: samples/s of ExpertDataset with 0 and 2 loader workers, per preset.

The baseline in the same run is reading the stored arrays alone (q, q_next: no observation),
so the ratio is the cost of building point clouds on the fly. Needs an expert file, e.g. from
``elmp generate-data --env mixed --n 64 --out /tmp/d.h5``. Run:

    python benchmarks/bench_dataset.py /tmp/d.h5 [--batches 20]
"""

from __future__ import annotations

import argparse
import time

import torch


def rate(loader, batches: int, batch_size: int) -> float:
    it = iter(loader)
    next(it)  # start-up (workers, caches) is not counted
    t0 = time.perf_counter()
    for _ in range(batches):
        next(it)
    return batches * batch_size / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("path")
    ap.add_argument("--batches", type=int, default=20)
    ap.add_argument("--batch-size", type=int, default=64)
    args = ap.parse_args()
    from elmp.data.dataset import ExpertDataset

    for preset in ("cpu", "paper"):
        ds = ExpertDataset(args.path, preset, seed=0)

        class Arrays(torch.utils.data.Dataset):
            def __len__(self):
                return len(ds)

            def __getitem__(self, i):
                k, t = divmod(i, ds.T - 1)
                return torch.as_tensor(ds.trajectories[k, t]), torch.as_tensor(ds.trajectories[k, t + 1])

        bs = args.batch_size
        base = rate(torch.utils.data.DataLoader(Arrays(), batch_size=bs, shuffle=True), args.batches, bs)
        for workers in (0, 2):
            dl = torch.utils.data.DataLoader(
                ds, batch_size=bs, shuffle=True, num_workers=workers, persistent_workers=workers > 0
            )
            r = rate(dl, args.batches, bs)
            print(
                f"preset {preset:5s} ({ds.obs.total} points) workers {workers}: {r:8.0f} samples/s "
                f"(arrays only: {base:8.0f}/s, ratio {r / base:.3f})"
            )


if __name__ == "__main__":
    main()
