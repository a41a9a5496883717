#!/usr/bin/env bash
# APG from the shipped (distilled) model on the training families, one pass of sampled problems
# (the transfer study's recipe, which lifted Bin's network alone 68 -> 75 %), snapshots at 64 / 128 / 256
# iterations, each judged by the network alone on the selection set (runs/sel100.json).
set -uo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH=${SRC:-src}
for it in 64 128 256; do
  .venv/bin/python -m elmp finetune --checkpoint src/elmp/checkpoints/elmp-cpu.pt --env tabletop cubby dresser \
    --out runs/apg10/apg.pt --w-target 30 --target-form distance --batch-size 16 --max-steps $it --lr 1e-4 \
    --seed 32000 --val-n 0 --checkpoint-every 16 --threads 1 --quiet
  cp runs/apg10/apg.pt runs/apg10/apg-$it.pt
  .venv/bin/python -m elmp evaluate --planner network --checkpoint runs/apg10/apg-$it.pt --problems runs/sel100.json \
    --batch-size 20 --threads 1 --json runs/apg10/sel-$it.json --records runs/apg10/sel-$it.records.jsonl --quiet
  python3 -c "import json; d=json.load(open('runs/apg10/sel-$it.json')); print('apg $it: network alone', d['success_rate'], 'env coll', d['env_collision_rate'], flush=True)"
done
