"""Rank 0's side of a training run, shared by BC and APG: CSV + TensorBoard log, progress bar,
checkpoints (latest every N steps and at the end; ``<stem>.best.pt`` on the best validation)."""

from __future__ import annotations

import csv
import os

from elmp.policy.checkpoint import save_checkpoint


def stem(path: str) -> str:
    return path[:-3] if path.endswith(".pt") else path


class CsvLog:
    """metrics.csv (rows past a resumed step are dropped, so a restart duplicates nothing) and TB."""

    def __init__(self, log_dir: str, start_step: int, fields: tuple[str, ...]):
        self.fields = fields
        os.makedirs(log_dir, exist_ok=True)
        self.path = os.path.join(log_dir, "metrics.csv")
        rows = []
        if os.path.exists(self.path):
            with open(self.path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= start_step]
        tmp = self.path + ".tmp"
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fields)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.path)
        self.f = open(self.path, "a", newline="")
        self.w = csv.DictWriter(self.f, fields)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(log_dir, purge_step=start_step + 1)
        except ImportError:  # tensorboard is optional (pip install tensorboard)
            self.tb = None

    def row(self, r: dict) -> None:
        self.w.writerow({k: r.get(k, "") for k in self.fields})
        self.f.flush()
        if self.tb is not None:
            for k, v in r.items():
                if k != "step" and isinstance(v, float):
                    self.tb.add_scalar(k, v, r["step"])

    def close(self) -> None:
        self.f.close()
        if self.tb is not None:
            self.tb.close()


class Recorder:
    def __init__(self, out: str, log_dir: str | None, start_step: int, total: int, fields, label: str,
                 progress: bool, checkpoint_every: int, best: float = -1.0):  # fmt: skip
        self.out, self.every, self.best = out, checkpoint_every, best
        self.log = CsvLog(log_dir or stem(out) + ".logs", start_step, fields)
        self.bar = None
        if progress:
            from elmp.progress import progress_bar

            self.bar = progress_bar(label)
            self.bar.start()
            self.task = self.bar.add_task(label, total=total, completed=start_step, info="")

    def validated(self, metrics: dict, payload) -> None:
        """Keep ``<stem>.best.pt`` at the best ``val_success`` so far (payload() builds the dict)."""
        if metrics["val_success"] > self.best:
            self.best = metrics["val_success"]
            save_checkpoint(stem(self.out) + ".best.pt", payload(metrics))

    def step(self, step: int, row: dict, last: bool, payload, metrics: dict, info: str) -> None:
        self.log.row(row)
        if step % self.every == 0 or last:
            save_checkpoint(self.out, payload(metrics))
        if self.bar is not None:
            if metrics:
                info += f"  val {metrics['val_success']:.0%}"
            self.bar.update(self.task, completed=step, info=info)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
        self.log.close()
