#!/usr/bin/env bash
# A trained model of the second robot (the KUKA iiwa 7 of pybullet's data, robot/robots/iiwa7.yaml):
# expert data on tabletop and cubby (the dresser's shelves are out of its reach with a flange tool),
# BC of the local network, then the network alone, the policy and the hybrid on NH held-out iiwa problems a family
# (tabletop seed 9000 has no problem 17 for this arm: its sampler finds none in 50 scenes).
#   bash reports/house/iiwa_model.sh [OUT] [N_PER_FAMILY] [BC_STEPS]
# Every command resumes when rerun (generate-data by shard, train-bc by checkpoint).
set -euo pipefail
OUT=${1:-runs/iiwa}; N=${2:-600}; STEPS=${3:-3000}; THREADS=${THREADS:-1}; NH=${NH:-15}
mkdir -p "$OUT"
for env in tabletop cubby; do
  seed=$([ "$env" = tabletop ] && echo 40001 || echo 40002)
  elmp generate-data --robot iiwa7 --env "$env" --n "$N" --seed "$seed" --workers 1 --quiet --out "$OUT/expert-$env.h5"
done
[ -f "$OUT/expert.h5" ] || elmp merge-data "$OUT/expert-tabletop.h5" "$OUT/expert-cubby.h5" --out "$OUT/expert.h5"
elmp train-bc --data "$OUT/expert.h5" --kind local --goal-q --preset cpu --out "$OUT/bc.pt" --max-steps "$STEPS" \
  --val-n 0 --checkpoint-every 250 --threads "$THREADS" --quiet
for env in tabletop cubby; do
  seed=$([ "$env" = tabletop ] && echo 9000 || echo 9001)
  [ -f "$OUT/heldout-$env.json" ] || elmp problems --robot iiwa7 --env "$env" --n "$NH" --seed "$seed" --out "$OUT/heldout-$env.json"
done
python - "$OUT" <<'PY'
import json, sys
out = sys.argv[1]
a, b = (json.load(open(f"{out}/heldout-{e}.json")) for e in ("tabletop", "cubby"))
a["problems"] += b["problems"]
json.dump(a, open(f"{out}/heldout.json", "w"))
PY
for planner in network policy hybrid; do
  elmp evaluate --planner "$planner" --checkpoint "$OUT/bc.pt" --problems "$OUT/heldout.json" --threads "$THREADS" \
    --json "$OUT/$planner.json" --records "$OUT/$planner.records.jsonl" --quiet || [ $? -eq 3 ]  # (3: some failed)
done
