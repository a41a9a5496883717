#!/usr/bin/env bash
# The clearance projection's settings for `--planner policy` (the shipped network + projection + homing),
# judged on the 100 selection problems (runs/sel100.json; never the held-out set), continuous verifier:
#   bash reports/learning/projection_sweep.sh OUTDIR
# Each line: iterations, max correction (rad), margin (m), cloud points. Resumable per setting.
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${1:?outdir}; mkdir -p "$OUT"
SEL=${SEL:-runs/sel100.json}
while read -r it cap margin pts; do
  name="it$it-cap$cap-m$margin-p$pts"
  [ -f "$OUT/$name.json" ] && continue
  .venv/bin/python -m elmp evaluate --planner policy --problems "$SEL" --batch-size 20 --threads 1 \
    --clearance-iterations "$it" --clearance-max-correction "$cap" --clearance-margin "$margin" \
    --clearance-cloud-points "$pts" --json "$OUT/$name.json" --records "$OUT/$name.records.jsonl" --quiet || [ $? -eq 3 ]
  python3 -c "import json; d=json.load(open('$OUT/$name.json')); print('$name', d['success_rate'], d['env_collision_rate'])"
done <<'LIST'
3 0.02 0.05 16384
6 0.02 0.05 16384
3 0.04 0.05 16384
6 0.04 0.05 16384
3 0.02 0.07 16384
3 0.02 0.05 32768
3 0.02 0.08 16384
3 0.02 0.09 16384
3 0.02 0.10 16384
6 0.04 0.07 16384
6 0.04 0.08 16384
3 0.02 0.07 32768
LIST
