#!/usr/bin/env bash
# L3: a DAgger round from l2 (its own states on 3,072 fresh problems, seed 43000, labelled by its policy),
# with round 6's labels a + b; lr 5e-4 halved every 500, 1,500 steps (j2 / n3's recipe, shorter)
set -euo pipefail
cd /work/main
export PATH=/work/main/.venv/bin:$PATH
O=runs/r18; L=runs/r15; C=reports/learning/checkpoints/l2-eighteenth.pt
elmp teacher-labels --checkpoint $C --n 3072 --seed 43000 --threads 2 --out $O/labels-l2.h5 --quiet
elmp train-bc --data artifacts/expert-cpu.h5 --labels $L/labels-a.h5 $L/labels-b.h5 $O/labels-l2.h5 --expert-weight 0 \
  --init $C --kind local --goal-q --out $O/student-l3.pt --max-steps 1500 --lr 5e-4 --lr-decay 0.5 \
  --lr-decay-steps 500 --val-n 0 --checkpoint-every 250 --threads 2 --seed 11 --quiet \
  --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true lookahead=true lookahead_target=true
elmp evaluate --planner network --checkpoint $O/student-l3.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-l3.json --records $O/sel-l3.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare $O/sel-l2.records.jsonl $O/sel-l3.records.jsonl --labels l2 l3
