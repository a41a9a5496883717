#!/usr/bin/env bash
# The reproduction of the paper's experiments at the scale of the `cpu` preset (issue 8).
#
#   bash reports/reproduction/run.sh [STAGE ...]     # default: every stage, in order
#
# Stages: sets bc apg ablation transfer eval report. Every stage resumes: a finished output is
# skipped, a training run continues from its checkpoint, so after a stop rerun the same command.
# Heavy outputs go to $ELMP_RUNS (default runs/repro, gitignored); metrics files (small) go to
# reports/reproduction/metrics and are committed; `report` turns them into reports/reproduction/report/.
#
# Costs measured on the 2-core CPU box (idle): BC 0.5 s/step (batch 64), APG 24 s/iteration
# (batch 16, H 69), evaluation of 300 problems by a policy ~6 min, transfer ~1 h per family.
# Knobs (environment): THREADS (2), BC_STEPS (12000, the shipped ELMP net), CMP_STEPS (2000: the
# Table I / III / ablation nets), APG_STEPS (120), DATA (artifacts/expert-cpu.h5).
set -euo pipefail
cd "$(dirname "$0")/../.."

R=${ELMP_RUNS:-runs/repro}
M=reports/reproduction/metrics
T=${THREADS:-2}
DATA=${DATA:-artifacts/expert-cpu.h5}
BC_STEPS=${BC_STEPS:-12000}
CMP_STEPS=${CMP_STEPS:-2000}
APG_STEPS=${APG_STEPS:-120}
ENVS="tabletop cubby dresser"
mkdir -p "$R" "$M"
say() { echo "[$(date -u +%H:%M:%S)] $*"; }

# BC of one net, goal-configuration conditioned (the pose-only nets did not learn to reach at our
# data scale, see reproduction.md); $1 out, $2 kind, $3 steps, then extra flags
bc() {
  local out=$1 kind=$2 steps=$3; shift 3
  say "BC $kind -> $out ($steps steps)"
  elmp train-bc --data "$DATA" --out "$out" --preset cpu --kind "$kind" --goal-q --max-steps "$steps" \
    --lr 1e-3 --lr-decay 0.5 --lr-decay-steps 3000 --val-every 1000 --val-n 32 --checkpoint-every 250 \
    --threads "$T" --quiet "$@"
}

# APG from a BC checkpoint; $1 init, $2 out, then extra flags (e.g. --w-cartesian for APG-Cartesian)
apg() {
  local init=$1 out=$2; shift 2
  say "APG $init -> $out ($APG_STEPS iterations)"
  elmp finetune --checkpoint "$init" --env $ENVS --out "$out" --w-target 100 --max-steps "$APG_STEPS" \
    --lr 1e-4 --lr-decay 0.5 --lr-decay-steps 400 --val-every 25 --val-n 24 --val-steps 100 \
    --checkpoint-every 5 --threads "$T" --quiet "$@"
}

# a copy of a training run's checkpoint at exactly step $3 (default CMP_STEPS, where the comparison nets stop)
snapshot_at() {
  local src=$1 dst=$2 at=${3:-$CMP_STEPS}
  [ -f "$dst" ] && return 0
  python - "$src" "$dst" "$at" <<'EOF'
import shutil, sys, torch
src, dst, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
ck = torch.load(src, map_location="cpu", weights_only=False)
if ck["step"] != n:
    sys.exit(f"{src} is at step {ck['step']}, not {n}: train it to {n} first")
shutil.copyfile(src, dst)
EOF
}

evaluate() {  # $1 name, $2 checkpoint, $3 problem file; again when the checkpoint has moved on
  local name=$1 ck=$2 problems=$3
  [ -f "$ck" ] || { say "skip $name: no $ck yet"; return 0; }
  if [ -f "$M/$name.json" ]; then
    python - "$M/$name.json" "$ck" <<'EOF' && return 0
import json, sys, torch
done = json.load(open(sys.argv[1]))["planner_config"]["step"]
sys.exit(0 if done == torch.load(sys.argv[2], map_location="cpu", weights_only=False)["step"] else 1)
EOF
  fi
  say "evaluate $name"
  elmp evaluate --problems "$problems" --checkpoint "$ck" --batch-size 16 --threads "$T" \
    --json "$M/$name.json" --records "$M/$name.records.jsonl" --quiet
}

stage_sets() {  # 100 problems per env: heldout (== reports/baselines' sample), hard, cabinet, bin
  [ -f "$R/sets/heldout.json" ] && [ -f "$R/sets/bin.json" ] && return 0
  elmp benchmark-sets --out "$R/sets" --n-per-env 100 --sets heldout hard cabinet bin --workers 1 --quiet
}

stage_bc() {
  # the ELMP net: trained to CMP_STEPS first (its snapshot is the comparison net), then on to BC_STEPS
  bc "$R/bc-elmp.pt" elmp "$CMP_STEPS"
  snapshot_at "$R/bc-elmp.pt" "$R/bc-elmp-$CMP_STEPS.pt"
  bc "$R/bc-mpinets.pt" mpinets "$CMP_STEPS"
  bc "$R/bc-bbox.pt" bbox "$CMP_STEPS"
  bc "$R/bc-elmp.pt" elmp "$BC_STEPS"
}

stage_apg() {
  apg "$R/bc-elmp.pt" "$R/apg-elmp.pt"                                      # the shipped candidate
  apg "$R/bc-elmp-$CMP_STEPS.pt" "$R/apg-elmp-$CMP_STEPS.pt"                 # Table I, ELMP
  # then a target term whose gradient keeps its size near the goal (later flags win): 60 iterations
  # (the shipped model, chosen by its validation success), then on to 100
  local d="$R/apgd-elmp-$CMP_STEPS"
  apg "$R/apg-elmp-$CMP_STEPS.pt" "$d.pt" --w-target 30 --target-form distance --max-steps 60 --val-every 20
  snapshot_at "$d.pt" "$d-s60.pt" 60
  apg "$R/apg-elmp-$CMP_STEPS.pt" "$d.pt" --w-target 30 --target-form distance --max-steps 100 --val-every 20
  apg "$R/bc-elmp-$CMP_STEPS.pt" "$R/apgc-elmp-$CMP_STEPS.pt" --w-cartesian 1  # APG-Cartesian
  apg "$R/bc-mpinets.pt" "$R/apg-mpinets.pt"                                 # Table I, MπNets-style
  apg "$R/bc-mpinets.pt" "$R/apgc-mpinets.pt" --w-cartesian 1
  apg "$R/bc-bbox.pt" "$R/apg-bbox.pt"                                       # Table III
}

stage_ablation() {  # data size: the first 1,000 / 4,000 tasks (~975 / ~3,900 trajectories) vs all
  for n in 1000 4000; do
    bc "$R/bc-elmp-d$n.pt" elmp "$CMP_STEPS" --data-limit "$n"
    apg "$R/bc-elmp-d$n.pt" "$R/apg-elmp-d$n.pt"
  done
}

stage_transfer() {
  for env in cabinet bin; do
    say "transfer to $env"
    elmp transfer --checkpoint "$R/bc-elmp-$CMP_STEPS.pt" --env "$env" --out "$R/transfer-$env" \
      --threads "$T" --quiet  # held out: the first 48 problems of the $env set
  done
}

stage_eval() {
  local H=$R/sets/heldout.json X=$R/sets/hard.json
  evaluate elmp-bc "$R/bc-elmp.pt" "$H"
  evaluate elmp-apg "$R/apg-elmp.pt" "$H"
  evaluate elmp-bc-$CMP_STEPS "$R/bc-elmp-$CMP_STEPS.pt" "$H"
  evaluate elmp-apg-$CMP_STEPS "$R/apg-elmp-$CMP_STEPS.pt" "$H"
  evaluate elmp-apgd-$CMP_STEPS-s60 "$R/apgd-elmp-$CMP_STEPS-s60.pt" "$H"
  evaluate elmp-apgd-$CMP_STEPS "$R/apgd-elmp-$CMP_STEPS.pt" "$H"
  evaluate elmp-apgc-$CMP_STEPS "$R/apgc-elmp-$CMP_STEPS.pt" "$H"
  for k in mpinets bbox; do
    evaluate $k-bc "$R/bc-$k.pt" "$H"
    evaluate $k-apg "$R/apg-$k.pt" "$H"
  done
  evaluate mpinets-apgc "$R/apgc-mpinets.pt" "$H"
  evaluate elmp-apg-$CMP_STEPS-hard "$R/apg-elmp-$CMP_STEPS.pt" "$X"  # Table III
  evaluate bbox-apg-hard "$R/apg-bbox.pt" "$X"
  for n in 1000 4000; do
    evaluate elmp-bc-d$n "$R/bc-elmp-d$n.pt" "$H"
    evaluate elmp-apg-d$n "$R/apg-elmp-d$n.pt" "$H"
  done
}

stage_report() {
  local files=() labels=() name
  for name in elmp-bc-$CMP_STEPS elmp-apg-$CMP_STEPS elmp-apgd-$CMP_STEPS-s60 elmp-apgd-$CMP_STEPS elmp-apgc-$CMP_STEPS mpinets-bc mpinets-apg mpinets-apgc \
              bbox-bc bbox-apg elmp-bc elmp-apg; do
    [ -f "$M/$name.json" ] && files+=("$M/$name.json") && labels+=("$name")
  done
  for name in optimizer rrtconnect aitstar mpc; do
    files+=("reports/baselines/$name.json") && labels+=("$name")
  done
  elmp report "${files[@]}" --labels "${labels[@]}" --out reports/reproduction/report
}

stages=("$@")
[ ${#stages[@]} -eq 0 ] && stages=(sets bc apg ablation transfer eval report)
for s in "${stages[@]}"; do
  declare -F "stage_$s" >/dev/null || { echo "unknown stage $s; known: sets bc apg ablation transfer eval report" >&2; exit 2; }
  say "stage $s"
  "stage_$s"
done
