#!/usr/bin/env bash
# Every planner re-measured with the continuous verifier (issue 27), on the held-out and hard
# sets, on the 2-core CPU box; two chains side by side (one core each), so every time in the
# outputs was measured beside one other job.
#
#   bash reports/verification/run.sh [CHECKPOINT]     (default: the model shipped in the package)
#
# Outputs under runs/verification/ (metrics JSON + per-problem records).
set -uo pipefail
cd "$(dirname "$0")/../.."
command -v elmp >/dev/null 2>&1 || PATH="$PWD/.venv/bin:$PATH"
CK=${1:-src/elmp/checkpoints/elmp-cpu.pt}
R=runs/verification
S=runs/sets
mkdir -p "$R"
[ -f "$S/heldout.json" ] || elmp benchmark-sets --out "$S" --n-per-env 100 --workers 1 --quiet

ev() {  # name problems planner [options...]: exit 3 (some problem failed) is a result, not an error
  local name=$1 problems=$2 planner=$3
  shift 3
  [ -f "$R/$name.json" ] && return 0
  elmp evaluate --problems "$problems" --planner "$planner" --json "$R/$name.json" --records "$R/$name.records.jsonl" \
    --trajectories "$R/$name.trajectories.json" --quiet "$@"
  local rc=$?
  [ $rc -eq 0 ] || [ $rc -eq 3 ] || echo "evaluate $name failed with $rc" >&2
}

chain_a() {
  ev policy-heldout "$S/heldout.json" policy --checkpoint "$CK" --batch-size 20 --threads 1
  ev network-heldout "$S/heldout.json" network --checkpoint "$CK" --batch-size 20 --threads 1
  ev hybrid-heldout "$S/heldout.json" hybrid --checkpoint "$CK" --threads 1
  ev policy-hard "$S/hard.json" policy --checkpoint "$CK" --batch-size 20 --threads 1
}
chain_b() {
  ev rrtconnect-heldout "$S/heldout.json" rrtconnect
  ev hybrid-hard "$S/hard.json" hybrid --checkpoint "$CK" --threads 1
  ev rrtconnect-hard "$S/hard.json" rrtconnect
}
chain_a > "$R/chain_a.log" 2>&1 &
chain_b > "$R/chain_b.log" 2>&1 &
wait
