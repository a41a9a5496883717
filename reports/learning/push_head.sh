#!/usr/bin/env bash
# Seventeenth session: the Jacobian head's push as a scaled MLP, more tool keypoints, and the clearance term at
# the learning rate that fits.
#   bash reports/learning/push_head.sh OUTDIR [LABELS_DIR]
# LABELS_DIR holds labels-a.h5 / labels-b.h5 / labels-val.h5 of the round-6 student (see jacobian_head.sh).
# Every arm is j1's recipe of the sixteenth session (BC from the round-6 student on labels a + b only, 2,500
# steps, lr 1e-3 halved every 500, seed 10) with one change:
#   c1: + --label-clearance 2 (the one-sided clearance term at the labelled states)
#   m1: the push an MLP of width 64 on the keypoint block's hidden layer, x 0.05 (push_hidden, push_scale)
#   t1: m1 with 48 tool keypoints instead of 16 (n_tool_keypoints; the new ones widen in at zero)
#   h1: the round-6 student held (--train-only push.), only a normal push trained: exact clearance in (each
#       keypoint's nearest raw scene point), a length along its outward normal out (push_normal), x 0.1
#   n2: h1's network with every weight trained (the exact clearance in 2 cm units, as the code now reads it)
#   n3: a DAgger round from n2 (its labels on 3,072 fresh problems, seed 43000, with a + b; lr 5e-4, seed 11)
# Each judged by label_error.py on labels-val and by the network alone on the 100 selection problems
# (runs/sel100.json), paired with j1 (sixteenth session: bash reports/learning/jacobian_head.sh makes it, or
# J1=... points at it). Resumable: every command in it resumes.
set -euo pipefail
O=${1:?outdir}; L=${2:-runs/r15}; SEL=${SEL:-runs/sel100.json}; THREADS=${THREADS:-2}
J1=${J1:-runs/r16/student-j1.pt}
mkdir -p "$O"
R6=$O/round6.pt  # the round-6 student (from git: the shipped file at 76c3e8f)
[ -f "$R6" ] || git show 76c3e8f:src/elmp/checkpoints/elmp-cpu.pt > "$R6"
bc() {  # name -- extra train-bc arguments
  local name=$1; shift
  elmp train-bc --data artifacts/expert-cpu.h5 --labels "$L/labels-a.h5" "$L/labels-b.h5" --expert-weight 0 \
    --init "$R6" --kind local --goal-q --out "$O/student-$name.pt" --max-steps 2500 --lr 1e-3 --lr-decay 0.5 \
    --lr-decay-steps 500 --val-n 0 --checkpoint-every 500 --threads "$THREADS" --seed 10 --quiet "$@"
  python reports/learning/label_error.py "$L/labels-val.h5" "$O/student-$name.pt"
  elmp evaluate --planner network --checkpoint "$O/student-$name.pt" --problems "$SEL" --batch-size 20 \
    --threads "$THREADS" --json "$O/sel-$name.json" --records "$O/sel-$name.records.jsonl" --quiet || [ $? -eq 3 ]
}
bc c1 --network jacobian_head=true --label-clearance 2
bc m1 --network jacobian_head=true push_hidden=64 push_scale=0.05
bc t1 --network jacobian_head=true push_hidden=64 push_scale=0.05 n_tool_keypoints=48
NORMAL=(exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true)
bc h1 --network "${NORMAL[@]}" --train-only push.
bc n2 --network "${NORMAL[@]}"
for n in h1 n2; do python reports/learning/head_share.py "$L/labels-val.h5" "$O/student-$n.pt"; done
elmp teacher-labels --checkpoint "$O/student-n2.pt" --n 3072 --seed 43000 --threads "$THREADS" --out "$O/labels-n3.h5"
elmp train-bc --data artifacts/expert-cpu.h5 --labels "$L/labels-a.h5" "$L/labels-b.h5" "$O/labels-n3.h5" \
  --expert-weight 0 --init "$O/student-n2.pt" --kind local --goal-q --out "$O/student-n3.pt" --max-steps 2500 --lr 5e-4 \
  --lr-decay 0.5 --lr-decay-steps 500 --val-n 0 --checkpoint-every 500 --threads "$THREADS" --seed 11 --quiet
elmp evaluate --planner network --checkpoint "$O/student-n3.pt" --problems "$SEL" --batch-size 20 --threads "$THREADS" \
  --json "$O/sel-n3.json" --records "$O/sel-n3.records.jsonl" --quiet || [ $? -eq 3 ]
for n in j1 n2; do elmp evaluate --planner policy --checkpoint "$([ $n = j1 ] && echo "$J1" || echo "$O/student-n2.pt")" \
  --problems "$SEL" --batch-size 20 --threads "$THREADS" --json "$O/selpol-$n.json" --records "$O/selpol-$n.records.jsonl" \
  --quiet || [ $? -eq 3 ]; done
elmp evaluate --planner network --checkpoint "$J1" --problems "$SEL" --batch-size 20 --threads "$THREADS" \
  --json "$O/sel-j1.json" --records "$O/sel-j1.records.jsonl" --quiet || [ $? -eq 3 ]
elmp compare "$O/selpol-j1.records.jsonl" "$O/selpol-n2.records.jsonl" --labels j1 n2
for n in c1 m1 t1 h1 n2 n3; do elmp compare "$O/sel-j1.records.jsonl" "$O/sel-$n.records.jsonl" --labels j1 "$n"; done
elmp compare "$O/sel-m1.records.jsonl" "$O/sel-t1.records.jsonl" --labels m1 t1
