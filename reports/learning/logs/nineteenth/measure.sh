#!/usr/bin/env bash
# A candidate on the held-out 300 (network alone, policy, hybrid) and on the hard set and the unseen
# families (network alone, policy), each paired with the shipped model's records (metrics-sixteenth).
#   bash measure.sh CHECKPOINT OUT [THREADS]       (resumes: a finished file is skipped)
set -euo pipefail
cd /work/main
C=${1:?checkpoint}; O=${2:?out dir}; T=${3:-2}
export PATH=/work/main/.venv/bin:$PATH
mkdir -p $O
M=${BASE:-reports/reproduction/metrics-sixteenth}  # the records paired with (BASE=... to pair with another model)
run() {  # planner set
  local bs="--batch-size 20"; [ $1 = hybrid ] && bs=""  # (the hybrid plans one problem at a time)
  [ -s $O/$1-$2.json ] || elmp evaluate --planner $1 --checkpoint $C --problems runs/sets/$2.json $bs \
    --threads $T --json $O/$1-$2.json --records $O/$1-$2.records.jsonl --quiet || [ $? -eq 3 ]
  elmp compare $M/$1-$2.records.jsonl $O/$1-$2.records.jsonl --labels ${BASE_LABEL:-j1} new
}
run network heldout
run policy heldout
for S in hard cabinet bin; do run network $S; run policy $S; done
run hybrid heldout
