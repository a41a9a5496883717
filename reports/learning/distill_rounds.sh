#!/usr/bin/env bash
# Teacher-student rounds (elmp.training.distill): label the student's states with the policy's step,
# train the network on the labels aggregated so far, judge the network alone on the selection set.
#   bash reports/learning/distill_rounds.sh OUTDIR ROUNDS [N_PER_ROUND] [BC_STEPS] [EXPERT_WEIGHT]
# Resumable: every command in it resumes (labels by chunk, BC by checkpoint, evaluate by journal).
# FROM=K continues an earlier run in OUTDIR at round K: the labels of rounds 1..K-1 found there are
# aggregated with the new ones, and the student starts from START (default: the shipped model).
# The selection set: elmp problems --env tabletop|cubby|dresser --seed 8020|8021|8022 --n 34|33|33, merged
# (runs/sel100.json); never the held-out set.
set -euo pipefail
OUT=${1:?outdir}; ROUNDS=${2:-3}; N=${3:-768}; STEPS=${4:-1500}; EW=${5:-0}
SEL=${SEL:-runs/sel100.json}; THREADS=${THREADS:-2}; LR=${LR:-5e-5}; LW=${LW:-1}
mkdir -p "$OUT"
student=${START:-src/elmp/checkpoints/elmp-cpu.pt}
FROM=${FROM:-1}
labels=()
for r in $(seq 1 $((FROM - 1))); do
  [ -f "$OUT/labels-r$r.h5" ] || { echo "FROM=$FROM: $OUT/labels-r$r.h5 is missing" >&2; exit 2; }
  labels+=("$OUT/labels-r$r.h5")
done
for r in $(seq "$FROM" "$ROUNDS"); do
  elmp teacher-labels --checkpoint "$student" --n "$N" --seed $((30000 + r)) --threads "$THREADS" \
    --out "$OUT/labels-r$r.h5"
  labels+=("$OUT/labels-r$r.h5")
  elmp train-bc --data artifacts/expert-cpu.h5 --labels "${labels[@]}" --expert-weight "$EW" --label-weight "$LW" \
    --init "$student" --kind local --goal-q --out "$OUT/student-r$r.pt" --max-steps "$STEPS" --lr "$LR" \
    --lr-decay-steps 100000 --val-n 0 --checkpoint-every 250 --threads "$THREADS" --seed "$r" --quiet
  elmp evaluate --planner network --checkpoint "$OUT/student-r$r.pt" --problems "$SEL" --batch-size 20 \
    --threads "$THREADS" --json "$OUT/sel-r$r.json" --records "$OUT/sel-r$r.records.jsonl" --quiet || [ $? -eq 3 ]  # (3: some problems failed)
  python -c "import json,sys; d=json.load(open('$OUT/sel-r$r.json')); print('round $r: network alone', d['success_rate'], 'env coll', d['env_collision_rate'])"
  student="$OUT/student-r$r.pt"
done
