#!/usr/bin/env bash
# l2 on the hard set and the unseen families (network alone), beside the shipped model's records
set -euo pipefail
cd /work/main
O=runs/r18/heldout-l2
for S in hard cabinet bin; do
  .venv/bin/elmp evaluate --planner network --checkpoint reports/learning/checkpoints/l2-eighteenth.pt --problems runs/sets/$S.json \
    --batch-size 20 --threads 2 --json $O/network-$S.json --records $O/network-$S.records.jsonl --quiet || [ $? -eq 3 ]
  .venv/bin/elmp compare reports/reproduction/metrics-sixteenth/network-$S.records.jsonl $O/network-$S.records.jsonl --labels j1 l2
done
