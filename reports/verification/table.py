"""The re-measured table of reports/verification/README.md from the outputs of run.sh.

python reports/verification/table.py [runs/verification]
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from elmp.evaluation.metrics import wilson

ROWS = [
    ("hybrid (default)", "hybrid-heldout"), ("policy (projection + homing)", "policy-heldout"),
    ("network alone (`--planner network`)", "network-heldout"), ("RRTConnect", "rrtconnect-heldout"),
    ("hybrid, hard set", "hybrid-hard"), ("policy, hard set", "policy-hard"), ("RRTConnect, hard set", "rrtconnect-hard"),
]  # fmt: skip


def main(folder="runs/verification") -> int:
    R = Path(folder)
    print(
        "| planner | success (95 % CI) | env collision | self collision | within 1 cm | statuses | solution time "
        "median / p95 | largest step, densified |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for label, name in ROWS:
        if not (R / f"{name}.json").exists():
            continue
        m = json.loads((R / f"{name}.json").read_text())
        ts = json.loads((R / f"{name}.trajectories.json").read_text())
        n, k = len(ts), sum(bool(t.get("success")) for t in ts)
        lo, hi = wilson(k, n)
        st = Counter(t["status"] for t in ts)
        times = np.array([t["planning_time_s"] for t in ts if t.get("planning_time_s") is not None])
        stages = Counter(t.get("stage") for t in ts if t.get("success") and t.get("stage"))
        stage = (" (" + ", ".join(f"{s} {c}" for s, c in stages.most_common()) + ")") if stages else ""
        print(
            f"| {label} | {100 * k / n:.1f} % ({100 * lo:.1f}–{100 * hi:.1f}){stage} | "
            f"{100 * m['env_collision_rate']:.1f} % | {100 * m['self_collision_rate']:.1f} % | "
            f"{100 * m['position_within_1cm']:.1f} % | {', '.join(f'{s} {c}' for s, c in st.most_common())} | "
            f"{np.median(times):.2f} / {np.percentile(times, 95):.2f} s | "
            f"{max(t.get('max_joint_step_rad', 0) for t in ts):.3f} rad, {sum(bool(t.get('densified_from')) for t in ts)} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
