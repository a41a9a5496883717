#!/usr/bin/env bash
# A second selection set of 300 (runs/sel300b.json: elmp problems --env tabletop|cubby|dresser --seed
# 8030|8031|8032 --n 100, merged; held-out seeds untouched): the candidates, network alone, 1 thread
set -uo pipefail
cd /work/main
export PATH=/work/main/.venv/bin:$PATH
O=runs/r19/selb; mkdir -p $O
declare -A C=([j1]=src/elmp/checkpoints/elmp-cpu.pt [l2]=reports/learning/checkpoints/l2-eighteenth.pt
  [l4]=runs/r19/student-l4.pt [l4x2]=runs/r19/l4x2.pt [l5]=runs/r19/student-l5.pt)
for m in "$@"; do
  [ -s $O/$m.json ] || elmp evaluate --planner network --checkpoint ${C[$m]:-runs/r19/student-$m.pt} --problems runs/sel300b.json \
    --batch-size 20 --threads 1 --json $O/$m.json --records $O/$m.records.jsonl --quiet | grep -E "^all|problems/s"
done
