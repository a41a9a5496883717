#!/bin/bash
# Transfer by APG alone with the shipped model (j1), 4 APG passes per budget at lr 2e-5 (chosen on
# runs/r18/sel-{bin,cabinet}.json by a 32-iteration probe: lr 1e-4 lost Cabinet's reaching), beside BC on
# expert data of the same problems (4 epochs); evaluated on the benchmark sets, network alone and policy.
E=$1
export PYTHONPATH=/tmp/snap18/src PATH=/work/main/.venv/bin:$PATH
cd /work/main
elmp transfer --checkpoint src/elmp/checkpoints/elmp-cpu.pt --env $E --out runs/r18/transfer/$E \
  --budgets 64 256 1024 --batch-size 16 --w-target 30 --target-form distance --apg-lr 2e-5 --apg-passes 4 \
  --eval-problems runs/sets/$E.json --n-eval 100 --threads 1 --quiet
