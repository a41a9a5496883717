#!/usr/bin/env bash
# One DAgger round with the stronger teacher (l8.sh's recipe): PREV's own states on 3,072 fresh training
# problems labelled by --planner policy with 6 projection iterations and taper 0.10 m, then BC from PREV
# on every label so far (LABELS_EXTRA: this session's earlier rounds), then both selection sets.
#   bash round.sh PREV_CKPT NAME LABEL_SEED TRAIN_SEED [EXTRA_LABELS ...]
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap20a/src PATH=/work/main/.venv/bin:$PATH
C=${1:?prev}; N=${2:?name}; LS=${3:?label seed}; TS=${4:?train seed}; shift 4
O=runs/r20; L=runs/r15; P=runs/r19
[ -s $O/labels-$N.h5 ] || elmp teacher-labels --checkpoint $C --n 3072 --seed $LS --threads 2 --out $O/labels-$N.h5 --quiet \
  --clearance-iterations 6 --clearance-taper 0.10
elmp train-bc --data artifacts/expert-cpu.h5 --labels $L/labels-a.h5 $L/labels-b.h5 runs/r18/labels-l2.h5 $P/labels-l3.h5 \
  $P/labels-l5.h5 $P/labels-l6.h5 $O/labels-l7s.h5 "$@" $O/labels-$N.h5 --expert-weight 0 --init $C --kind local --goal-q \
  --out $O/student-$N.pt --max-steps 1500 --lr 5e-4 --lr-decay 0.5 --lr-decay-steps 500 --val-n 0 --checkpoint-every 250 \
  --threads 2 --seed $TS --quiet --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 \
  push_normal=true lookahead=true lookahead_target=true lookahead_steps=2
bash reports/learning/logs/twentieth/sel.sh $N
