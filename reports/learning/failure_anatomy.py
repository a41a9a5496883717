"""Where the network alone fails: for each environment collision of a records file (``elmp evaluate
--records``), how far along the path the first one lies (``first_env_s``: 0 = start, 1 = end), which
body and obstacle, and whether the policy (network + projection + homing) solved the same problem.

    python reports/learning/failure_anatomy.py NETWORK.records.jsonl POLICY.records.jsonl
"""

from __future__ import annotations

import collections
import json
import sys


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    net = [json.loads(line) for line in open(argv[0])]
    pol = {r["problem_id"]: r for r in map(json.loads, open(argv[1]))}
    outcome = collections.Counter()
    bodies = collections.Counter()
    where = collections.Counter()
    for r in net:
        key = (
            "success"
            if r["success"]
            else ("env collision" if r["env_collision"] else "self collision" if r["self_collision"] else "not reached")
        )
        outcome[(r["env"], key)] += 1
        if not r["env_collision"]:
            continue
        c = r["collision"]
        s = c.get("first_env_s")
        part = (
            "start (s < 0.2)"
            if s is not None and s < 0.2
            else "end (s > 0.7)"
            if s is not None and s > 0.7
            else "middle"
        )
        p = pol.get(r["problem_id"])
        where[(part, "policy solves it" if p and p["success"] else "policy fails too")] += 1
        body = (c.get("first_env_pair") or ["?"])[0]
        bodies["tool" if str(body).startswith("tool") else str(body)] += 1
    print(f"{len(net)} problems; outcomes by environment:")
    for (env, key), n in sorted(outcome.items()):
        print(f"  {env:10s} {key:15s} {n}")
    print("first environment collision: where along the path, and the policy on the same problem:")
    for (part, pk), n in sorted(where.items()):
        print(f"  {part:16s} {pk:18s} {n}")
    print("colliding body:", dict(bodies.most_common()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
