#!/usr/bin/env bash
# L8: a DAgger round from l7 (two looks) on its own states (seed 48000), labelled by a stronger teacher
# (6 projection iterations instead of 3, taper 0.10 m instead of 0.25: on sel300b, --planner policy with
# l7, env collisions 7.3 -> 5.7 %, success equal; teacher.sh), with every label so far (round 6's a + b,
# l2's, l3's, l5's, l6's); two looks, from l7, lr 5e-4 halved every 500, 1,500 steps
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap20a/src PATH=/work/main/.venv/bin:$PATH
O=runs/r20; mkdir -p $O; L=runs/r15; P=runs/r19; C7=$P/student-l7.pt
[ -s $O/labels-l7s.h5 ] || elmp teacher-labels --checkpoint $C7 --n 3072 --seed 48000 --threads 2 --out $O/labels-l7s.h5 --quiet \
  --clearance-iterations 6 --clearance-taper 0.10
elmp train-bc --data artifacts/expert-cpu.h5 --labels $L/labels-a.h5 $L/labels-b.h5 runs/r18/labels-l2.h5 $P/labels-l3.h5 \
  $P/labels-l5.h5 $P/labels-l6.h5 $O/labels-l7s.h5 --expert-weight 0 --init $C7 --kind local --goal-q --out $O/student-l8.pt --max-steps 1500 \
  --lr 5e-4 --lr-decay 0.5 --lr-decay-steps 500 --val-n 0 --checkpoint-every 250 --threads 2 --seed 16 --quiet \
  --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true lookahead=true \
  lookahead_target=true lookahead_steps=2
elmp evaluate --planner network --checkpoint $O/student-l8.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-l8.json --records $O/sel-l8.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare $P/sel-l7.records.jsonl $O/sel-l8.records.jsonl --labels l7 l8
