#!/usr/bin/env bash
# --planner policy with l5: the projection's taper near the target (default 0.25 m) and homing radius
# (default 3 cm), on the second selection set; paired with the defaults
set -uo pipefail
cd /work/main
export PATH=/work/main/.venv/bin:$PATH
O=runs/r19/selb
probe() {  # name flags...
  local n=$1; shift
  [ -s $O/pol-l5-$n.json ] || elmp evaluate --planner policy --checkpoint runs/r19/student-l5.pt --problems runs/sel300b.json \
    --batch-size 20 --threads 1 --json $O/pol-l5-$n.json --records $O/pol-l5-$n.records.jsonl --quiet "$@" | grep -E "^(all|cubby)"
  elmp compare $O/pol-l5.records.jsonl $O/pol-l5-$n.records.jsonl --labels default $n
}
probe taper10 --clearance-taper 0.10
probe taper05 --clearance-taper 0.05
probe home0 --homing-radius 0
probe home1 --homing-radius 0.01
# --clearance-goal-floor (each sphere's margin at least this fraction of its clearance at the goal configuration):
# an option built, measured (floor.log, floor2.log: no change) and removed, not committed
# probe floor5 --clearance-goal-floor 0.5
# probe floor8 --clearance-goal-floor 0.8
probe cloud64k --clearance-cloud-points 65536
# probe cloud64k-floor5 --clearance-cloud-points 65536 --clearance-goal-floor 0.5
