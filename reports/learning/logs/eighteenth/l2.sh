#!/usr/bin/env bash
# L2: l1 with the look-ahead length also reading the TCP distance to the target at q + dq (the projection tapers near it)
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap18d/src PATH=/work/main/.venv/bin:$PATH
O=runs/r18; L=runs/r15; name=l2
elmp train-bc --data artifacts/expert-cpu.h5 --labels $L/labels-a.h5 $L/labels-b.h5 --expert-weight 0 \
  --init runs/r16/round6.pt --kind local --goal-q --out $O/student-$name.pt --max-steps 2500 --lr 1e-3 \
  --lr-decay 0.5 --lr-decay-steps 500 --val-n 0 --checkpoint-every 250 --threads 2 --seed 10 --quiet \
  --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true lookahead=true lookahead_target=true
elmp evaluate --planner network --checkpoint $O/student-$name.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-$name.json --records $O/sel-$name.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare runs/r17/sel-n2.records.jsonl $O/sel-$name.records.jsonl --labels n2 $name
elmp compare runs/r16/sel-j1.records.jsonl $O/sel-$name.records.jsonl --labels j1 $name
python /tmp/snap18d/reports/learning/label_error.py $L/labels-val.h5 $O/student-$name.pt
