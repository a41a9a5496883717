#!/usr/bin/env bash
# Stronger teachers? --planner policy with l7 on the second selection set: the projection's iteration
# count / per-iteration bound / taper (the defaults when this ran: 3 / 0.02 rad / 0.25 m, spelled out
# below so that a rerun measures the same; the defaults since: 6 iterations, taper 0.10 m); paired with them
set -uo pipefail
cd /work/main
export PATH=/work/main/.venv/bin:$PATH PYTHONPATH=/tmp/snap20a/src
O=runs/r20/selb; mkdir -p $O
probe() {  # name flags...
  local n=$1; shift
  [ -s $O/pol-l7-$n.json ] || elmp evaluate --planner policy --checkpoint runs/r19/student-l7.pt --problems runs/sel300b.json \
    --batch-size 20 --threads 1 --json $O/pol-l7-$n.json --records $O/pol-l7-$n.records.jsonl --quiet \
    --clearance-iterations 3 --clearance-taper 0.25 "$@" | grep -E "^(all|cubby)|problems/s"
  [ $n = default ] || elmp compare $O/pol-l7-default.records.jsonl $O/pol-l7-$n.records.jsonl --labels default $n
}
probe default
probe it6 --clearance-iterations 6
probe it6t10 --clearance-iterations 6 --clearance-taper 0.10
probe mc04 --clearance-max-correction 0.04
probe it10t10 --clearance-iterations 10 --clearance-taper 0.10
probe it6t05 --clearance-iterations 6 --clearance-taper 0.05
