#!/usr/bin/env bash
# One teacher-student round whose labels add the hybrid's verified path where the student collides
# (elmp teacher-labels --recovery), against the same round without them (same student, same problems):
#   bash reports/learning/recovery_round.sh OUTDIR [N] [BC_STEPS]
# Both continue the ninth session's run (runs/distill/a: student-r9.pt, labels r1..r9), train BC from
# round 9 on all labels, and judge the network alone on the 100 selection problems (never the held-out set).
# Resumable: every command in it resumes.
set -euo pipefail
OUT=${1:?outdir}; N=${2:-1536}; STEPS=${3:-2000}
A=${A:-runs/distill/a}; SEL=${SEL:-runs/sel100.json}; THREADS=${THREADS:-2}
mkdir -p "$OUT"
old=(); for r in 1 2 3 4 5 6 7 8 9; do old+=("$A/labels-r$r.h5"); done
for kind in rec plain; do
  flag=(); [ "$kind" = rec ] && flag=(--recovery)
  elmp teacher-labels --checkpoint "$A/student-r9.pt" --n "$N" --seed 30010 --threads "$THREADS" "${flag[@]}" \
    --out "$OUT/labels-r10-$kind.h5"
done
for kind in rec plain; do
  elmp train-bc --data artifacts/expert-cpu.h5 --labels "${old[@]}" "$OUT/labels-r10-$kind.h5" --expert-weight 0 \
    --init "$A/student-r9.pt" --kind local --goal-q --out "$OUT/student-$kind.pt" --max-steps "$STEPS" --lr 5e-5 \
    --lr-decay-steps 100000 --val-n 0 --checkpoint-every 250 --threads "$THREADS" --seed 10 --quiet
  elmp evaluate --planner network --checkpoint "$OUT/student-$kind.pt" --problems "$SEL" --batch-size 20 \
    --threads "$THREADS" --json "$OUT/sel-$kind.json" --records "$OUT/sel-$kind.records.jsonl" --quiet || [ $? -eq 3 ]
  python -c "import json; d=json.load(open('$OUT/sel-$kind.json')); print('$kind: network alone', d['success_rate'], 'env coll', d['env_collision_rate'])"
done
