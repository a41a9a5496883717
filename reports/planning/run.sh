#!/usr/bin/env bash
# The planners of issue 17 on the held-out sets: the learned policy alone, the hybrid planner
# (stage by stage) and RRTConnect, measured on the 2-core CPU box. Two chains run side by side
# (one core each), so every time in the outputs was measured beside one other job.
#
#   bash reports/planning/run.sh [CHECKPOINT]        (default: the model shipped in the package)
#
# Outputs under runs/planning/ (metrics JSON + per-problem records); the tables in
# reports/planning/README.md come from `python reports/planning/stage_table.py ...` on them.
set -uo pipefail
cd "$(dirname "$0")/../.."
command -v elmp >/dev/null 2>&1 || PATH="$PWD/.venv/bin:$PATH"  # the README's venv, when not activated
CK=${1:-src/elmp/checkpoints/elmp-cpu.pt}
R=runs/planning
S=runs/sets
mkdir -p "$R"
[ -f "$S/heldout.json" ] || elmp benchmark-sets --out "$S" --n-per-env 100 --workers 1 --quiet
[ -f "$R/robometrics.json" ] || elmp import-problems ../shared/formats/robometrics_demo_set.yaml \
  --format robometrics --out "$R/robometrics.json"

ev() {  # name problems planner [options...]: exit 3 (some problem failed) is a result, not an error
  local name=$1 problems=$2 planner=$3
  shift 3
  [ -f "$R/$name.json" ] && return 0
  elmp evaluate --problems "$problems" --planner "$planner" --json "$R/$name.json" --records "$R/$name.records.jsonl" \
    --quiet "$@"
  local rc=$?
  [ $rc -eq 0 ] || [ $rc -eq 3 ] || echo "evaluate $name failed with $rc" >&2
}

chain_a() {
  ev policy-heldout "$S/heldout.json" policy --checkpoint "$CK" --batch-size 16 --threads 1  # + clearance projection
  ev network-heldout "$S/heldout.json" policy --checkpoint "$CK" --batch-size 16 --threads 1 --clearance-iterations 0
  ev hybrid-heldout "$S/heldout.json" hybrid --checkpoint "$CK" --threads 1
  ev hybrid-cabinet "$S/cabinet.json" hybrid --checkpoint "$CK" --threads 1
  ev hybrid-bin "$S/bin.json" hybrid --checkpoint "$CK" --threads 1
  ev hybrid-robometrics "$R/robometrics.json" hybrid --checkpoint "$CK" --threads 1
}
chain_b() {
  ev rrtconnect-heldout "$S/heldout.json" rrtconnect
  ev hybrid-hard "$S/hard.json" hybrid --checkpoint "$CK" --threads 1
  ev rrtconnect-hard "$S/hard.json" rrtconnect
  ev policy-hard "$S/hard.json" policy --checkpoint "$CK" --batch-size 16 --threads 1
  ev rrtconnect-robometrics "$R/robometrics.json" rrtconnect
}
chain_a > "$R/chain_a.log" 2>&1 &
chain_b > "$R/chain_b.log" 2>&1 &
wait
python reports/planning/stage_table.py "hybrid held-out=$R/hybrid-heldout.json" "policy alone=$R/policy-heldout.json" \
  "network alone=$R/network-heldout.json" \
  "RRTConnect=$R/rrtconnect-heldout.json" "hybrid hard=$R/hybrid-hard.json" "RRTConnect hard=$R/rrtconnect-hard.json" \
  "hybrid cabinet=$R/hybrid-cabinet.json" "hybrid bin=$R/hybrid-bin.json" \
  "hybrid robometrics=$R/hybrid-robometrics.json" "RRTConnect robometrics=$R/rrtconnect-robometrics.json"
