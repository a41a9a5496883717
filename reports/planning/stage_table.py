"""The hybrid planner's stage table from ``elmp evaluate`` metrics files (``stages``, ``statuses``).

Stages run in order (policy → selection → refinement → fallback), so the success of a hybrid
with only the first k stages is the share solved by those k stages of one run: one evaluation
gives every row. Classical planners and the policy alone are rows of their own.

    python reports/planning/stage_table.py hybrid=runs/planning/hybrid-heldout.json \\
        policy=runs/planning/policy-heldout.json rrtconnect=runs/planning/rrtconnect-heldout.json
"""

from __future__ import annotations

import json
import sys

ORDER = ("policy", "selection", "refine", "fallback")
LABEL = {
    "policy": "policy (first rollout, verified)",
    "selection": "+ selection (8 rollouts)",
    "refine": "+ refinement (optimizer seeded by the best rollout)",
    "fallback": "+ fallback (RRTConnect)",
}


def pct(x):
    return "–" if x is None else f"{100 * x:.1f} %"


def sec(x):
    return "–" if x is None else f"{x:.2f} s"


def rows(label: str, doc: dict) -> list[str]:
    n = doc["n"]
    stages = doc.get("stages")
    if not stages:
        return [
            f"| {label} | {pct(doc['success_rate'])} | | {sec(doc.get('solution_time_median_s'))} | "
            f"{sec(doc.get('solution_time_p95_s'))} | {sec(doc['solution_time_s'])} |"
        ]
    out, cum = [], 0
    for s in ORDER:
        st = stages.get(s, {"n": 0, "share": 0.0, "median_time_s": None, "p95_time_s": None})
        cum += st["n"]
        out.append(
            f"| {label}: {LABEL[s]} | {pct(cum / n)} | {pct(st['share'])} | {sec(st['median_time_s'])} | "
            f"{sec(st['p95_time_s'])} | |"
        )
    out[-1] = out[-1][:-1] + f"{sec(doc['solution_time_s'])} |"
    return out


def main(argv):
    print(
        "| planner / stage | success (cumulative) | solved by this stage | median time of those | p95 "
        "| mean time, all |"
    )
    print("|---|---|---|---|---|---|")
    for arg in argv:
        label, path = arg.split("=", 1)
        with open(path) as f:
            doc = json.load(f)
        for r in rows(f"{label} (n = {doc['n']})", doc):
            print(r)


if __name__ == "__main__":
    main(sys.argv[1:])
