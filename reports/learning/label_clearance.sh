#!/usr/bin/env bash
# The one-sided clearance term at the labelled states (train-bc --label-clearance), against the same
# BC without it: fresh labels of the shipped student on 6,144 training problems (two files, seeds
# 40000 / 41000), BC from the shipped student on them, 2,000 steps, lr 5e-5, seed 10; the network
# alone on the 100 selection problems (runs/sel100.json, never the held-out set).
#   bash reports/learning/label_clearance.sh OUTDIR [WEIGHT]
# Resumable: every command in it resumes.
set -euo pipefail
O=${1:?outdir}; W=${2:-2}; SEL=${SEL:-runs/sel100.json}; THREADS=${THREADS:-2}
mkdir -p "$O"
elmp teacher-labels --n 3072 --seed 40000 --threads "$THREADS" --out "$O/labels-a.h5"
elmp teacher-labels --n 3072 --seed 41000 --threads "$THREADS" --out "$O/labels-b.h5"
for arm in clr ctl; do
  extra=(); [ "$arm" = clr ] && extra=(--label-clearance "$W")
  elmp train-bc --data artifacts/expert-cpu.h5 --labels "$O/labels-a.h5" "$O/labels-b.h5" --expert-weight 0 \
    --init src/elmp/checkpoints/elmp-cpu.pt --kind local --goal-q --out "$O/student-$arm.pt" --max-steps 2000 \
    --lr 5e-5 --lr-decay-steps 100000 --val-n 0 --checkpoint-every 250 --threads "$THREADS" --seed 10 --quiet \
    "${extra[@]}"
  elmp evaluate --planner network --checkpoint "$O/student-$arm.pt" --problems "$SEL" --batch-size 20 \
    --threads "$THREADS" --json "$O/sel-$arm.json" --records "$O/sel-$arm.records.jsonl" --quiet || [ $? -eq 3 ]
done
elmp evaluate --planner network --problems "$SEL" --batch-size 20 --threads "$THREADS" \
  --json "$O/sel-shipped.json" --records "$O/sel-shipped.records.jsonl" --quiet || [ $? -eq 3 ]
elmp compare "$O/sel-shipped.records.jsonl" "$O/sel-clr.records.jsonl" --labels shipped clearance
elmp compare "$O/sel-ctl.records.jsonl" "$O/sel-clr.records.jsonl" --labels control clearance
