"""Learning curves against CPU time from train-bc / finetune logs (``<out stem>.logs/metrics.csv``).

Wall time is rebuilt from the logs themselves: every 50 steps a row holds ``samples_per_s`` over
those 50 steps (validation included), so the time of a row is the sum of 50 · samples-per-step /
samples_per_s over the rows before it. Each run here ran on one thread of the same 2-core box,
beside the other run, so equal wall time is equal CPU time.

    python reports/learning/curves.py --runs local=runs/bc-local.logs/metrics.csv \\
        elmp=runs/bc-elmp-cmp.logs/metrics.csv --samples-per-step local=392 elmp=64 \\
        --out reports/learning/bc-equal-compute.png
"""

from __future__ import annotations

import argparse
import csv


def read(path: str, per_step: int) -> list[dict]:
    rows, t, last_step = [], 0.0, 0
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            step = int(r["step"])
            if r.get("samples_per_s"):
                t += (step - last_step) * per_step / float(r["samples_per_s"])
                last_step = step
            rows.append(
                {"step": step, "t": t, **{k: float(v) for k, v in r.items() if v not in ("", None) and k != "step"}}
            )
    return rows


def labelled(args: list[str], cast=str) -> dict:
    """``["LABEL=VALUE", …]`` -> {LABEL: cast(VALUE)} (the scripts' run and parameter lists)."""
    return {k: cast(v) for k, v in (a.split("=", 1) for a in args)}


def pyplot():
    """matplotlib's pyplot on the file-only backend (these scripts never open a window)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, axes, out: str) -> None:
    """Grid and legend on every panel, then the PNG."""
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", nargs="+", required=True, help="LABEL=metrics.csv")
    ap.add_argument("--samples-per-step", nargs="+", required=True, help="LABEL=N")
    ap.add_argument("--out", required=True)
    ap.add_argument("--max-minutes", type=float, default=None, help="cut every run at this CPU time")
    args = ap.parse_args()
    plt = pyplot()
    per = labelled(args.samples_per_step, int)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for label, path in labelled(args.runs).items():
        rows = read(path, per[label])
        if args.max_minutes:
            rows = [r for r in rows if r["t"] <= 60 * args.max_minutes]
        val = [r for r in rows if "val_success" in r]
        tm = [r["t"] / 60 for r in rows]
        act = [r["action"] for r in rows]
        w = 50  # a running mean over 50 steps: one batch's loss depends on which trajectories it holds
        smooth = [sum(act[max(0, i - w + 1) : i + 1]) / len(act[max(0, i - w + 1) : i + 1]) for i in range(len(act))]
        axes[0].plot(tm, smooth, label=f"{label} (mean of 50 steps)", lw=1.2)
        axes[1].plot([r["t"] / 60 for r in val], [r["val_reached"] for r in val], "o-", label=f"{label} reached")
        axes[1].plot([r["t"] / 60 for r in val], [r["val_success"] for r in val], "s--", label=f"{label} success")
        axes[2].plot([r["t"] / 60 for r in val], [100 * r["val_position_error"] for r in val], "o-", label=label)
        last = val[-1] if val else {}
        print(
            f"{label}: {rows[-1]['step']} steps in {rows[-1]['t'] / 60:.1f} CPU-min; last validation "
            f"success {last.get('val_success')}, reached {last.get('val_reached')}, "
            f"collision {last.get('val_collision')}, median position error {last.get('val_position_error')}"
        )
    axes[0].set(yscale="log", xlabel="CPU minutes (1 thread)", ylabel="BC action loss (batch)")
    axes[1].set(xlabel="CPU minutes (1 thread)", ylabel="validation (32 problems, mesh-checked)")
    axes[2].set(xlabel="CPU minutes (1 thread)", ylabel="median final position error (cm)", yscale="log")
    save(fig, axes, args.out)


if __name__ == "__main__":
    main()
