#!/usr/bin/env bash
# teacher-student with exact clearance: the shipped student widened (exact_clearance, zero-init: the same
# actions), trained on the aggregated labels of rounds 1-9, then further rounds labelled by the new student
set -uo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH=${SRC:-src}
OUT=${1:-runs/x11}; mkdir -p "$OUT"; THREADS=${THREADS:-2}
labels=(runs/distill/a/labels-r{1..9}.h5)
student=src/elmp/checkpoints/elmp-cpu.pt
for r in 10 11 12; do
  if [ $r -gt 10 ]; then
    .venv/bin/python -m elmp teacher-labels --checkpoint "$student" --n 768 --seed $((30000 + r)) --threads "$THREADS" \
      --out "$OUT/labels-r$r.h5" --quiet
    labels+=("$OUT/labels-r$r.h5")
  fi
  .venv/bin/python -m elmp train-bc --data artifacts/expert-cpu.h5 --labels "${labels[@]}" --expert-weight 0 --label-weight 1 \
    --init "$student" --kind local --goal-q --exact-clearance --out "$OUT/student-r$r.pt" --max-steps 1500 --lr 5e-5 \
    --lr-decay-steps 100000 --val-n 0 --checkpoint-every 250 --threads "$THREADS" --seed $r --quiet
  .venv/bin/python -m elmp evaluate --planner network --checkpoint "$OUT/student-r$r.pt" --problems runs/sel100.json --batch-size 20 \
    --threads "$THREADS" --json "$OUT/sel-r$r.json" --records "$OUT/sel-r$r.records.jsonl" --quiet
  python3 -c "import json; d=json.load(open('$OUT/sel-r$r.json')); print('round $r (exact clearance): network alone', d['success_rate'], 'env coll', d['env_collision_rate'], flush=True)"
  student="$OUT/student-r$r.pt"
done
