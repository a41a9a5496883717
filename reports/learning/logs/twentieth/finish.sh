#!/usr/bin/env bash
# The chosen candidate NAME (runs/r20/student-NAME.pt) on the held-out sets, paired with the shipped
# l6 (metrics-nineteenth; its policy rows measured with the old projection defaults), and l6's policy
# with the new defaults (so the model's share and the defaults' share can be told apart).
#   bash finish.sh NAME
set -euo pipefail
cd /work/main
export PATH=/work/main/.venv/bin:$PATH
N=${1:?name}; O=runs/r20/heldout-$N
BASE=reports/reproduction/metrics-nineteenth BASE_LABEL=l6 bash reports/learning/logs/nineteenth/measure.sh runs/r20/student-$N.pt $O 2
D=runs/r20/heldout-l6-newdefaults; mkdir -p $D
for S in heldout hard cabinet bin; do
  [ -s $D/policy-$S.json ] || elmp evaluate --planner policy --checkpoint runs/r19/student-l6.pt --problems runs/sets/$S.json \
    --batch-size 20 --threads 2 --json $D/policy-$S.json --records $D/policy-$S.records.jsonl --quiet || [ $? -eq 3 ]
  elmp compare reports/reproduction/metrics-nineteenth/policy-$S.records.jsonl $D/policy-$S.records.jsonl --labels l6-old l6-new
  elmp compare $D/policy-$S.records.jsonl $O/policy-$S.records.jsonl --labels l6-new $N
done
