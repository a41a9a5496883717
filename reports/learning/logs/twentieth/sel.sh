#!/usr/bin/env bash
# This session's candidates, network alone, on both selection sets (sel100, sel300b), paired with l6
#   bash sel.sh NAME...        (runs/r20/student-NAME.pt; a finished file is skipped)
set -uo pipefail
cd /work/main
export PATH=/work/main/.venv/bin:$PATH
O=runs/r20; mkdir -p $O/selb
for m in "$@"; do
  c=$O/student-$m.pt
  [ -s $O/sel-$m.json ] || elmp evaluate --planner network --checkpoint $c --problems runs/sel100.json --batch-size 20 \
    --threads 2 --json $O/sel-$m.json --records $O/sel-$m.records.jsonl --quiet | grep -E "^all"
  [ -s $O/selb/$m.json ] || elmp evaluate --planner network --checkpoint $c --problems runs/sel300b.json --batch-size 20 \
    --threads 2 --json $O/selb/$m.json --records $O/selb/$m.records.jsonl --quiet | grep -E "^all"
  elmp compare runs/r19/sel-l6.records.jsonl $O/sel-$m.records.jsonl --labels l6 $m | sed -n 2,4p
  elmp compare runs/r19/selb/l6.records.jsonl $O/selb/$m.records.jsonl --labels l6 $m | sed -n 2,4p
  python3 - $O/sel-$m.records.jsonl $O/selb/$m.records.jsonl <<'PY'
import json, sys
r = [json.loads(l) for f in sys.argv[1:] for l in open(f)]
s, c = sum(bool(x["success"]) for x in r), sum(bool(x["env_collision"]) for x in r)
print(f"selection 400: success {s}/{len(r)} = {100 * s / len(r):.2f} %, env collisions {c} = {100 * c / len(r):.2f} %")
PY
done
