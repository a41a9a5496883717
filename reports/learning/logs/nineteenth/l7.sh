#!/usr/bin/env bash
# L7: a DAgger round from l6 (two looks) on its own states (seed 47000), with every label so far
# (round 6's a + b, l2's, l3's, l5's); two looks, from l6, lr 5e-4 halved every 500, 1,500 steps
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap19d/src PATH=/work/main/.venv/bin:$PATH
O=runs/r19; L=runs/r15; C6=$O/student-l6.pt
elmp teacher-labels --checkpoint $C6 --n 3072 --seed 47000 --threads 2 --out $O/labels-l6.h5 --quiet
elmp train-bc --data artifacts/expert-cpu.h5 --labels $L/labels-a.h5 $L/labels-b.h5 runs/r18/labels-l2.h5 $O/labels-l3.h5 \
  $O/labels-l5.h5 $O/labels-l6.h5 --expert-weight 0 --init $C6 --kind local --goal-q --out $O/student-l7.pt --max-steps 1500 \
  --lr 5e-4 --lr-decay 0.5 --lr-decay-steps 500 --val-n 0 --checkpoint-every 250 --threads 2 --seed 15 --quiet \
  --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true lookahead=true \
  lookahead_target=true lookahead_steps=2
elmp evaluate --planner network --checkpoint $O/student-l7.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-l7.json --records $O/sel-l7.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare $O/sel-l6.records.jsonl $O/sel-l7.records.jsonl --labels l6 l7
bash reports/learning/logs/nineteenth/selb.sh l7
elmp compare $O/selb/l6.records.jsonl $O/selb/l7.records.jsonl --labels l6 l7
