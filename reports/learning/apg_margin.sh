#!/usr/bin/env bash
# APG from the shipped model, the projection's margin (5 cm) with and without the teacher term
set -uo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH=${SRC:-src}
mkdir -p runs/apg11
run() { name=$1; shift
  .venv/bin/python -m elmp finetune --checkpoint src/elmp/checkpoints/elmp-cpu.pt --env tabletop cubby dresser \
    --out runs/apg11/$name.pt --w-target 30 --target-form distance --batch-size 16 --max-steps 128 --lr 1e-4 \
    --seed 33000 --val-n 0 --checkpoint-every 16 --threads 1 --quiet "$@"
  .venv/bin/python -m elmp evaluate --planner network --checkpoint runs/apg11/$name.pt --problems runs/sel100.json \
    --batch-size 20 --threads 1 --json runs/apg11/sel-$name.json --records runs/apg11/sel-$name.records.jsonl --quiet
  python3 -c "import json; d=json.load(open('runs/apg11/sel-$name.json')); print('$name: network alone', d['success_rate'], 'env coll', d['env_collision_rate'], flush=True)"
}
run e5t10 --epsilon 0.05 --teacher --w-teacher 10
run e5 --epsilon 0.05
run e3t10 --teacher --w-teacher 10

