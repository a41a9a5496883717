"""APG validation against CPU time and against problems rolled out, from finetune logs
(``<out stem>.logs/metrics.csv``; ``s_per_iteration`` gives the time, ``--batch`` the problems
per iteration). Each run here ran on one thread of the same 2-core box beside other jobs.

    python reports/learning/apg_curves.py --runs b16=reports/learning/logs/apg3-local.csv \\
        b64=reports/learning/logs/apgb64-local.csv+reports/learning/logs/apgb64d-local.csv \\
        --batch b16=16 b64=64 --out reports/learning/apg-batch.png

(the batch-64 run draws a quarter of each batch from DAgger states from iteration 359 on)
"""

from __future__ import annotations

import argparse
import csv

from curves import labelled, pyplot, save  # this folder's BC-curve script


def read(path: str) -> list[dict]:
    """``path`` is one metrics.csv, or several joined by ``+`` (a run resumed into a new log: the
    logs in order, CPU time accumulated across them)."""
    parts = []
    for part in path.split("+"):
        with open(part, newline="") as f:
            parts.append(list(csv.DictReader(f)))
    rows, t = [], 0.0
    for k, part in enumerate(parts):
        nxt = int(parts[k + 1][0]["step"]) if k + 1 < len(parts) and parts[k + 1] else None
        for r in part:
            if nxt is not None and int(r["step"]) >= nxt:  # the resumed log redid this iteration
                break
            t += float(r["s_per_iteration"])
            rows.append({"step": int(r["step"]), "t": t, **{k: float(v) for k, v in r.items() if v and k != "step"}})
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", nargs="+", required=True, help="LABEL=metrics.csv")
    ap.add_argument("--batch", nargs="+", required=True, help="LABEL=problems per iteration")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    plt = pyplot()
    batch = labelled(args.batch, int)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for label, path in labelled(args.runs).items():
        val = [r for r in read(path) if "val_success" in r]
        for ax, x in ((axes[0], [r["t"] / 60 for r in val]), (axes[1], [r["step"] * batch[label] for r in val])):
            ax.plot(x, [100 * r["val_success"] for r in val], "o-", ms=3, label=f"{label} success")
            ax.plot(x, [100 * r["val_reached"] for r in val], ":", label=f"{label} reached")
        best = max(val, key=lambda r: r["val_success"])
        print(f"{label}: {val[-1]['step']} iterations, {val[-1]['t'] / 60:.0f} CPU-min; best validation "
              f"{best['val_success']:.3f} at iteration {best['step']}, last {val[-1]['val_success']:.3f}")  # fmt: skip
    axes[0].set(xlabel="CPU minutes (1 thread, beside other jobs)", ylabel="validation % (mesh-checked)")
    axes[1].set(xlabel="problems rolled out (iterations x batch)", ylabel="validation % (mesh-checked)")
    save(fig, axes, args.out)


if __name__ == "__main__":
    main()
