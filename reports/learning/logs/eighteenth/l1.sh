#!/usr/bin/env bash
# L1: n2's recipe (round 6 widened with exact clearance and the normal push, all weights, 2,500 steps at
# lr 1e-3 halved every 500, on round 6's labels of 6,144 problems) plus the look-ahead push at q + dq.
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap18c/src PATH=/work/main/.venv/bin:$PATH
O=runs/r18; L=runs/r15; name=l1
elmp train-bc --data artifacts/expert-cpu.h5 --labels $L/labels-a.h5 $L/labels-b.h5 --expert-weight 0 \
  --init runs/r16/round6.pt --kind local --goal-q --out $O/student-$name.pt --max-steps 2500 --lr 1e-3 \
  --lr-decay 0.5 --lr-decay-steps 500 --val-n 0 --checkpoint-every 250 --threads 2 --seed 10 --quiet \
  --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true lookahead=true
elmp evaluate --planner network --checkpoint $O/student-$name.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-$name.json --records $O/sel-$name.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare runs/r17/sel-n2.records.jsonl $O/sel-$name.records.jsonl --labels n2 $name
elmp compare runs/r16/sel-j1.records.jsonl $O/sel-$name.records.jsonl --labels j1 $name
python /tmp/snap18c/reports/learning/label_error.py $L/labels-val.h5 $O/student-$name.pt
