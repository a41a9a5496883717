#!/usr/bin/env bash
# Behaviour parity across a refactor: plan a fixed problem set with each planner and keep the
# records and trajectories, so that two checkouts can be compared exactly
# (python reports/house/parity_compare.py BEFORE AFTER).
#   bash reports/house/parity.sh OUTDIR [PROBLEMS] [CHECKPOINT]
# PROBLEMS defaults to the first 8 held-out problems of each family (runs/house/fixed24.json, made by
# this script from runs/sets/heldout.json); CHECKPOINT to a copy of the shipped model kept beside it.
set -euo pipefail
OUT=${1:?outdir}; PROBLEMS=${2:-runs/house/fixed24.json}; CK=${3:-runs/house/ck.pt}
mkdir -p "$OUT"
if [ ! -f "$PROBLEMS" ]; then
  python - "$PROBLEMS" <<'PY'
import json, sys
d = json.load(open("runs/sets/heldout.json"))
by = {}
for p in d["problems"]:
    by.setdefault(p["env"], []).append(p)
d["problems"] = [p for env in sorted(by) for p in by[env][:8]]
json.dump(d, open(sys.argv[1], "w"))
PY
fi
[ -f "$CK" ] || cp src/elmp/checkpoints/elmp-cpu.pt "$CK"
for planner in ${PLANNERS:-network policy hybrid rrtconnect optimizer}; do
  case $planner in network|policy|hybrid) opts=(--checkpoint "$CK" --threads 2) ;; *) opts=() ;; esac
  elmp evaluate --planner "$planner" "${opts[@]}" --problems "$PROBLEMS" --quiet --restart \
    --json "$OUT/$planner.json" --records "$OUT/$planner.records.jsonl" --trajectories "$OUT/$planner.traj.json" \
    || [ $? -eq 3 ]  # (3: some problems failed)
done
