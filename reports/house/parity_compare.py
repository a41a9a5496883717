"""Compare two runs of reports/house/parity.sh: per planner and problem, the verdict fields of the
records and the waypoints of the trajectories must be equal (times aside).

    python reports/house/parity_compare.py BEFORE_DIR AFTER_DIR
"""

import json
import sys
from pathlib import Path

import numpy as np

VERDICT = (
    "success",
    "has_trajectory",
    "n_waypoints",
    "env_collision",
    "self_collision",
    "tool_collision",
    "position_error_m",
    "joint_path_length_rad",
)


def _records(path: Path) -> dict:
    return {r["problem_id"]: r for r in map(json.loads, path.read_text().splitlines()) if r}


def _trajectories(path: Path) -> dict:
    d = json.loads(path.read_text())
    items = d if isinstance(d, list) else d.get("trajectories", [d])
    return {t["problem_id"]: np.asarray(t.get("configurations") or [], dtype=float) for t in items}


def main(before: str, after: str) -> int:
    bad = 0
    for rec in sorted(Path(before).glob("*.records.jsonl")):
        planner = rec.name.split(".")[0]
        other = Path(after) / rec.name
        if not other.exists():
            print(f"{planner}: missing in {after}")
            bad += 1
            continue
        a, b = _records(rec), _records(other)
        ta, tb = (
            _trajectories(rec.with_name(f"{planner}.traj.json")),
            _trajectories(other.with_name(f"{planner}.traj.json")),
        )
        diff = []
        for pid in a:
            for k in VERDICT:
                if a[pid].get(k) != b.get(pid, {}).get(k):
                    diff.append(f"{pid}.{k}: {a[pid].get(k)} != {b.get(pid, {}).get(k)}")
            qa, qb = ta.get(pid), tb.get(pid)
            if qa is None or qb is None or qa.shape != qb.shape or not np.array_equal(qa, qb):
                diff.append(f"{pid}: waypoints differ")
        n_ok = sum(bool(r["success"]) for r in a.values())
        print(f"{planner}: {len(a)} problems, {n_ok} successes before, {len(diff)} differences")
        for line in diff[:10]:
            print("   ", line)
        bad += bool(diff)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
