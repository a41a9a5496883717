#!/usr/bin/env bash
# L5: l3 trained with its look-ahead applied twice (lookahead_steps=2; the probe: l2 with two looks and no
# retraining, selection 73 % / env collisions 15 % vs 74 / 22), on round 6's a + b and the DAgger labels of
# l2 and l3; lr 5e-4 halved every 500, 1,500 steps (l3's recipe). Waits for l4.sh (one job at a time).
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap19b/src PATH=/work/main/.venv/bin:$PATH
while pgrep -f nineteenth/l4.sh > /dev/null; do sleep 20; done
O=runs/r19; L=runs/r15; C3=runs/r18/student-l3.pt
elmp train-bc --data artifacts/expert-cpu.h5 --labels $L/labels-a.h5 $L/labels-b.h5 runs/r18/labels-l2.h5 $O/labels-l3.h5 \
  --expert-weight 0 --init $C3 --kind local --goal-q --out $O/student-l5.pt --max-steps 1500 --lr 5e-4 --lr-decay 0.5 \
  --lr-decay-steps 500 --val-n 0 --checkpoint-every 250 --threads 2 --seed 13 --quiet \
  --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true lookahead=true \
  lookahead_target=true lookahead_steps=2
elmp evaluate --planner network --checkpoint $O/student-l5.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-l5.json --records $O/sel-l5.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare runs/r18/sel-l3.records.jsonl $O/sel-l5.records.jsonl --labels l3 l5
elmp compare $O/sel-l2x2.records.jsonl $O/sel-l5.records.jsonl --labels l2x2 l5
python reports/learning/with_options.py $C3 $O/l3x2.pt lookahead_steps=2
elmp evaluate --planner network --checkpoint $O/l3x2.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-l3x2.json --records $O/sel-l3x2.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare $O/sel-l5.records.jsonl $O/sel-l3x2.records.jsonl --labels l5 l3x2
