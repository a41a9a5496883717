#!/usr/bin/env bash
# The chosen student (chosen on the selection set) on the held-out 300, the hard 300 and the
# unseen families, network alone and with the policy's test-time layers, paired against the
# shipped model's records of the same problems (reports/verification/run.sh wrote those).
#   bash reports/learning/distill_heldout.sh runs/distill/a/student-r4.pt runs/distill/heldout
set -euo pipefail
CK=${1:?checkpoint}; OUT=${2:?outdir}; THREADS=${THREADS:-2}
mkdir -p "$OUT"
ev() {  # planner set
  elmp evaluate --planner "$1" --checkpoint "$CK" --problems "runs/sets/$2.json" --batch-size 20 --threads "$THREADS" \
    --json "$OUT/$1-$2.json" --records "$OUT/$1-$2.records.jsonl" --quiet || [ $? -eq 3 ]
}
ev network heldout
elmp compare runs/verification/network-heldout.records.jsonl "$OUT/network-heldout.records.jsonl" --labels shipped student
ev policy heldout
elmp compare runs/verification/policy-heldout.records.jsonl "$OUT/policy-heldout.records.jsonl" --labels shipped student
ev policy hard
elmp compare runs/verification/policy-hard.records.jsonl "$OUT/policy-hard.records.jsonl" --labels shipped student
for s in cabinet bin; do ev network $s; ev policy $s; done
# the shipped model on the unseen families (no records of them from the verification run)
CK=src/elmp/checkpoints/elmp-cpu.pt OUT="$OUT/shipped"; mkdir -p "$OUT"
for s in cabinet bin; do ev network $s; ev policy $s; done
