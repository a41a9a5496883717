#!/bin/bash
# Transfer by APG alone with the shipped model (l6) on Bin: the eighteenth session's study (transfer.sh)
# with the new model, 2 threads, alone on the machine
export PATH=/work/main/.venv/bin:$PATH
cd /work/main
elmp transfer --checkpoint src/elmp/checkpoints/elmp-cpu.pt --env bin --out runs/r19/transfer/bin \
  --budgets 64 256 1024 --batch-size 16 --w-target 30 --target-form distance --apg-lr 2e-5 --apg-passes 4 \
  --eval-problems runs/sets/bin.json --n-eval 100 --threads 2 --quiet
