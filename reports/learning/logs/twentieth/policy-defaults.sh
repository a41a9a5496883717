#!/usr/bin/env bash
# --planner policy's projection: the old defaults (3 iterations, taper 0.25 m; named "default", as they
# were when this ran) against the stronger teacher's (6 iterations, taper 0.10 m, the defaults since),
# with CKPT, on both selection sets; paired. Both spelled out, so a rerun measures the same two.
#   bash policy-defaults.sh CKPT NAME
set -uo pipefail
cd /work/main
export PATH=/work/main/.venv/bin:$PATH
C=${1:?ckpt}; N=${2:?name}; O=runs/r20/pol; mkdir -p $O
for s in sel100 sel300b; do
  for v in default it6t10; do
    f="--clearance-iterations 3 --clearance-taper 0.25"; [ $v = it6t10 ] && f="--clearance-iterations 6 --clearance-taper 0.10"
    [ -s $O/$N-$s-$v.json ] || elmp evaluate --planner policy --checkpoint $C --problems runs/$s.json --batch-size 20 \
      --threads 1 --json $O/$N-$s-$v.json --records $O/$N-$s-$v.records.jsonl --quiet $f | grep -E "^all|problems/s"
  done
  elmp compare $O/$N-$s-default.records.jsonl $O/$N-$s-it6t10.records.jsonl --labels default it6t10 | sed -n 2,5p
done
