#!/usr/bin/env bash
# Sixteenth session: a learning rate that fits the teacher's corrections, and the Jacobian head.
#   bash reports/learning/jacobian_head.sh OUTDIR [LABELS_DIR]
# LABELS_DIR holds labels-a.h5 / labels-b.h5 / labels-val.h5 of the shipped round-6 student
# (bash reports/learning/label_clearance.sh makes a and b; labels-val: elmp teacher-labels --n 384
# --seed 45000). Arms, each BC from the round-6 student on labels a + b only, 2,500 steps, lr 1e-3
# halved every 500, seed 10: r1 (the network as it is), j1 (widened with --network
# jacobian_head=true); then j2: a DAgger round from j1 (its labels on 3,072 fresh problems, seed
# 42000, aggregated with a + b; lr 5e-4 halved every 500, seed 11); j5k: j1 for 5,000 steps (lr
# halved every 1,000). Each judged by label_error.py
# on labels-val and by the network alone on the 100 selection problems (runs/sel100.json).
# Resumable: every command in it resumes.
set -euo pipefail
O=${1:?outdir}; L=${2:-runs/r15}; SEL=${SEL:-runs/sel100.json}; THREADS=${THREADS:-2}
mkdir -p "$O"
R6=$O/round6.pt  # the round-6 student, shipped until this session (from git: the file at 76c3e8f)
[ -f "$R6" ] || git show 76c3e8f:src/elmp/checkpoints/elmp-cpu.pt > "$R6"
bc() {  # name init lr seed labels... -- extra
  local name=$1 init=$2 lr=$3 seed=$4; shift 4
  local labels=(); while [ $# -gt 0 ] && [ "$1" != -- ]; do labels+=("$1"); shift; done; [ $# -gt 0 ] && shift
  elmp train-bc --data artifacts/expert-cpu.h5 --labels "${labels[@]}" --expert-weight 0 --init "$init" \
    --kind local --goal-q --out "$O/student-$name.pt" --max-steps "${STEPS:-2500}" --lr "$lr" --lr-decay 0.5 \
    --lr-decay-steps "${DECAY:-500}" --val-n 0 --checkpoint-every 500 --threads "$THREADS" --seed "$seed" --quiet "$@"
  python reports/learning/label_error.py "$L/labels-val.h5" "$O/student-$name.pt"
  elmp evaluate --planner network --checkpoint "$O/student-$name.pt" --problems "$SEL" --batch-size 20 \
    --threads "$THREADS" --json "$O/sel-$name.json" --records "$O/sel-$name.records.jsonl" --quiet || [ $? -eq 3 ]
}
bc r1 "$R6" 1e-3 10 "$L/labels-a.h5" "$L/labels-b.h5"
bc j1 "$R6" 1e-3 10 "$L/labels-a.h5" "$L/labels-b.h5" -- --network jacobian_head=true
elmp teacher-labels --checkpoint "$O/student-j1.pt" --n 3072 --seed 42000 --threads "$THREADS" --out "$O/labels-j2.h5"
bc j2 "$O/student-j1.pt" 5e-4 11 "$L/labels-a.h5" "$L/labels-b.h5" "$O/labels-j2.h5" -- --network jacobian_head=true
STEPS=5000 DECAY=1000 bc j5k "$R6" 1e-3 10 "$L/labels-a.h5" "$L/labels-b.h5" -- --network jacobian_head=true
elmp evaluate --planner network --checkpoint "$R6" --problems "$SEL" --batch-size 20 --threads "$THREADS" \
  --json "$O/sel-r6.json" --records "$O/sel-r6.records.jsonl" --quiet || [ $? -eq 3 ]
for n in r1 j1 j2 j5k; do elmp compare "$O/sel-r6.records.jsonl" "$O/sel-$n.records.jsonl" --labels round-6 "$n"; done
elmp compare "$O/sel-r1.records.jsonl" "$O/sel-j1.records.jsonl" --labels r1 j1
