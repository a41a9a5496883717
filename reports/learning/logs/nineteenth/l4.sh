#!/usr/bin/env bash
# (1) probe: l2 with its look-ahead applied twice (shared weights, no retraining; ELMP_LOOK_REPEAT in a
#     snapshot only) on the selection set; (2) L4: a DAgger round from l3 on its own states (seed 44000),
#     aggregated with round 6's a + b and l2's labels; lr 5e-4 halved every 500, 1,500 steps from l3
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap19a/src PATH=/work/main/.venv/bin:$PATH
O=runs/r19; L=runs/r15; mkdir -p $O
C2=reports/learning/checkpoints/l2-eighteenth.pt; C3=runs/r18/student-l3.pt
ELMP_LOOK_REPEAT=2 elmp evaluate --planner network --checkpoint $C2 --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-l2x2.json --records $O/sel-l2x2.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare runs/r18/sel-l2.records.jsonl $O/sel-l2x2.records.jsonl --labels l2 l2x2
elmp teacher-labels --checkpoint $C3 --n 3072 --seed 44000 --threads 2 --out $O/labels-l3.h5 --quiet
elmp train-bc --data artifacts/expert-cpu.h5 --labels $L/labels-a.h5 $L/labels-b.h5 runs/r18/labels-l2.h5 $O/labels-l3.h5 \
  --expert-weight 0 --init $C3 --kind local --goal-q --out $O/student-l4.pt --max-steps 1500 --lr 5e-4 --lr-decay 0.5 \
  --lr-decay-steps 500 --val-n 0 --checkpoint-every 250 --threads 2 --seed 12 --quiet \
  --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true lookahead=true lookahead_target=true
elmp evaluate --planner network --checkpoint $O/student-l4.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-l4.json --records $O/sel-l4.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare runs/r18/sel-l3.records.jsonl $O/sel-l4.records.jsonl --labels l3 l4
elmp compare runs/r18/sel-l2.records.jsonl $O/sel-l4.records.jsonl --labels l2 l4
