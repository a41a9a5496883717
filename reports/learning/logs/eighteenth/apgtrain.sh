#!/usr/bin/env bash
# APG from the shipped model on the training families at the learning rate that kept Bin and Cabinet
# reaching (2e-5; the tenth session's 1e-4 lowered the network alone here); snapshots at 64 and 128
# iterations, each judged by the network alone on the 100 selection problems.
set -euo pipefail
cd /work/main
while pgrep -f "runs/r18/transfer.sh" > /dev/null; do sleep 20; done
export PYTHONPATH=/tmp/snap18b/src PATH=/work/main/.venv/bin:$PATH
O=runs/r18/apgtrain; mkdir -p $O
for n in 64 128; do
  if [ ! -s $O/apg-$n.pt ]; then
    elmp finetune --checkpoint src/elmp/checkpoints/elmp-cpu.pt --env tabletop cubby dresser --out $O/apg.pt \
      --batch-size 16 --max-steps $n --lr 2e-5 --w-target 30 --target-form distance --seed 32000 --val-n 0 \
      --checkpoint-every 8 --threads 1 --quiet
    cp $O/apg.pt $O/apg-$n.pt
  fi
  elmp evaluate --planner network --checkpoint $O/apg-$n.pt --problems runs/sel100.json --batch-size 20 \
    --threads 1 --json $O/sel-$n.json --records $O/sel-$n.records.jsonl --quiet || [ $? -eq 3 ]
  elmp compare runs/r16/sel-j1.records.jsonl $O/sel-$n.records.jsonl --labels j1 apg-$n
done
