#!/usr/bin/env bash
# the shipped model on the held-out 300 with the current code: network, policy, hybrid, paired against the round-6 records
cd "$(dirname "$0")/../.."
OUT=${1:?outdir}; mkdir -p "$OUT"
export PYTHONPATH=${SRC:-src}
for pl in network policy hybrid; do
  extra=""; [ $pl != hybrid ] && extra="--batch-size 20"
  .venv/bin/python -m elmp evaluate --planner $pl --problems runs/sets/heldout.json $extra --threads 1 \
    --json $OUT/$pl-heldout.json --records $OUT/$pl-heldout.records.jsonl --quiet
  .venv/bin/python -m elmp compare runs/distill/heldout-r6/$pl-heldout.records.jsonl $OUT/$pl-heldout.records.jsonl --labels before after
done
