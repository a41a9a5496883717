#!/bin/bash
# Table I with the continuous verifier: every model this repository has shipped, the network alone
# (the paper's protocol, --planner network) on the same 300 held-out problems.
#   bash reports/reproduction/lineage.sh OUT [MODEL ...]     (default: every model below; resumes)
# The models are read from git history (the commit that shipped each one), so this runs on a fresh
# clone; the last two rows' records are those of metrics-fifteenth/ and metrics-sixteenth/.
set -euo pipefail
OUT=${1:?usage: lineage.sh OUT [MODEL ...]}; shift
THREADS=${THREADS:-1}
declare -A COMMIT=(
  [pn-bc2000]=4ca7577      # PointNet++ (cpu preset) + goal configuration, BC 2,000 steps on expert data
  [pn-apg140]=278dd45      # the same + APG 120 squared + 140 distance-target iterations
  [local-apg215]=71bd660   # local network, BC 15,400 steps (9.5 epochs) + APG 215 iterations
  [local-apgb64-350]=eda919b  # + 350 APG iterations at 64 problems
  [local-apg920]=7b0abd7   # + 920 APG iterations at 64 problems, DAgger-mixed (fifth session)
)
MODELS=("$@"); [ ${#MODELS[@]} -gt 0 ] || MODELS=(pn-bc2000 pn-apg140 local-apg215 local-apgb64-350 local-apg920)
mkdir -p "$OUT"
for m in "${MODELS[@]}"; do
  [ -s "$OUT/$m.json" ] && continue
  [ -s "$OUT/$m.pt" ] || git show "${COMMIT[$m]}:src/elmp/checkpoints/elmp-cpu.pt" > "$OUT/$m.pt"
  elmp evaluate --planner network --checkpoint "$OUT/$m.pt" --problems runs/sets/heldout.json --batch-size 20 \
    --threads "$THREADS" --json "$OUT/$m.json" --records "$OUT/$m.records.jsonl" --quiet || [ $? -eq 3 ]
done
