#!/bin/bash
# APG learning-rate probe for the shipped model on the unseen families (selection sets, not the benchmark sets)
set -e
E=$1; LR=$2; O=runs/r18/probe-$E-$LR
mkdir -p $O
elmp finetune --checkpoint src/elmp/checkpoints/elmp-cpu.pt --env $E --out $O/apg.pt --batch-size 16 --max-steps 32 \
  --lr $LR --w-target 30 --target-form distance --val-n 0 --threads 1 --quiet > $O/train.log 2>&1
for P in network policy; do
elmp evaluate --planner $P --checkpoint $O/apg.pt --problems runs/r18/sel-$E.json --batch-size 25 --threads 1 \
  --json $O/$P.json --records $O/$P.records.jsonl > $O/eval-$P.log 2>&1 || true
done
