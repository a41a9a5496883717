#!/usr/bin/env bash
# L6: a DAgger round from l5 (two looks) on its own states (seed 46000), with every label so far
# (round 6's a + b, l2's, l3's); trained with two looks from l5, lr 5e-4 halved every 500, 1,500 steps
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap19c/src PATH=/work/main/.venv/bin:$PATH
O=runs/r19; L=runs/r15; C5=$O/student-l5.pt
elmp teacher-labels --checkpoint $C5 --n 3072 --seed 46000 --threads 2 --out $O/labels-l5.h5 --quiet
elmp train-bc --data artifacts/expert-cpu.h5 --labels $L/labels-a.h5 $L/labels-b.h5 runs/r18/labels-l2.h5 $O/labels-l3.h5 \
  $O/labels-l5.h5 --expert-weight 0 --init $C5 --kind local --goal-q --out $O/student-l6.pt --max-steps 1500 --lr 5e-4 \
  --lr-decay 0.5 --lr-decay-steps 500 --val-n 0 --checkpoint-every 250 --threads 2 --seed 14 --quiet \
  --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true lookahead=true \
  lookahead_target=true lookahead_steps=2
elmp evaluate --planner network --checkpoint $O/student-l6.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-l6.json --records $O/sel-l6.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare $O/sel-l5.records.jsonl $O/sel-l6.records.jsonl --labels l5 l6
elmp compare $O/sel-l4x2.records.jsonl $O/sel-l6.records.jsonl --labels l4x2 l6
