#!/usr/bin/env bash
# l2, chosen on the selection set (74 % vs j1 71 %), on the held-out 300: network alone and policy
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap18d/src PATH=/work/main/.venv/bin:$PATH
O=runs/r18/heldout-l2; mkdir -p $O
for P in network policy; do
  elmp evaluate --planner $P --checkpoint runs/r18/student-l2.pt --problems runs/sets/heldout.json --batch-size 20 \
    --threads 2 --json $O/$P-heldout.json --records $O/$P-heldout.records.jsonl --quiet || [ $? -eq 3 ]
  elmp compare reports/reproduction/metrics-sixteenth/$P-heldout.records.jsonl $O/$P-heldout.records.jsonl --labels j1 l2
done
