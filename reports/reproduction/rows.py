"""The Markdown rows of reproduction.md's tables, from metrics files (run from the repository root):

    python reports/reproduction/rows.py NAME=LABEL ...   # NAME: reports/reproduction/metrics/NAME.json
    python reports/reproduction/rows.py PATH.json=LABEL ...   # any metrics file, its records beside it

Columns: success (Wilson 95 % interval), env / tool / self collision, smooth, within 1 / 5 cm, within
5 / 15 / 30 degrees, then the EE and joint path lengths averaged over every trajectory (the metrics
files average them over successful runs only: a handful of runs here). A metrics file re-scored
on a subset (``rescored_from``) takes its records from the full run's records file.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

from elmp.evaluation.metrics import METRIC_KEYS

M = "reports/reproduction/metrics"
# env collision, then the tool's share, then self collision … within 30 degrees (the metrics file's order)
RATES = (METRIC_KEYS[2], "tool_collision_rate", *METRIC_KEYS[3:10])


def pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def metrics_path(name: str) -> str:
    return name if name.endswith(".json") else f"{M}/{name}.json"


def records_of(doc: dict, name: str) -> list[dict]:
    src = doc.get("rescored_from")
    path = (src or metrics_path(name)).replace(".json", ".records.jsonl")
    ids = {p["id"] for p in json.load(open(doc["problems"]))["problems"]}
    recs = [r for r in map(json.loads, open(path)) if r["problem_id"] in ids]
    if len(recs) != doc["n"]:
        sys.exit(f"{name}: {len(recs)} records for {doc['n']} problems")
    return recs


def row(name: str, label: str) -> str:
    if not os.path.exists(metrics_path(name)):
        return f"| {label} | (not run) |"
    doc = json.load(open(metrics_path(name)))
    recs = records_of(doc, name)
    lo, hi = doc["ci95"]["success_rate"]
    ee = np.mean([r["ee_path_length_m"] for r in recs if r["ee_path_length_m"] is not None])
    joint = np.mean([r["joint_path_length_rad"] for r in recs if r["joint_path_length_rad"] is not None])
    cells = [f"{pct(doc['success_rate'])} ({pct(lo)}–{pct(hi)})"] + [pct(doc[k]) for k in RATES]
    return f"| {label} | " + " | ".join(cells + [f"{ee:.2f}", f"{joint:.2f}"]) + " |"


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        name, _, label = arg.partition("=")
        print(row(name, label or name))
