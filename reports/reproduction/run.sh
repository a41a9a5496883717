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
# Costs measured on the 2-core CPU box (idle): BC 0.5 s/step (batch 64), APG 15.5 s/iteration
# (batch 16, H 69, 2 threads; ~30 s with 1 thread beside another job), evaluation of 300 problems
# by a policy ~6 min (150: ~3 min), transfer ~1 h per family.
# Knobs (environment): THREADS (2), BC_STEPS (12000, the ELMP net's long run), CMP_STEPS (2000: the
# Table I / III / ablation nets), APG_STEPS (120), CMP_APG (30: the comparison nets' APG),
# DATA (artifacts/expert-cpu.h5), NOACT (1: the comparison APG runs without activation
# checkpointing, ~20 % faster, 8.6 GB peak RSS instead of 2.4 GB; 0 on a small machine).
set -euo pipefail
cd "$(dirname "$0")/../.."

R=${ELMP_RUNS:-runs/repro}
M=reports/reproduction/metrics
T=${THREADS:-2}
DATA=${DATA:-artifacts/expert-cpu.h5}
BC_STEPS=${BC_STEPS:-12000}
CMP_STEPS=${CMP_STEPS:-2000}
APG_STEPS=${APG_STEPS:-120}
CMP_APG=${CMP_APG:-30}
NOACT=${NOACT:-1}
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
  say "APG $init -> $out ($APG_STEPS iterations unless overridden: $*)"
  elmp finetune --checkpoint "$init" --env $ENVS --out "$out" --w-target 100 --max-steps "$APG_STEPS" \
    --lr 1e-4 --lr-decay 0.5 --lr-decay-steps 400 --val-every 25 --val-n 24 --val-steps 100 \
    --checkpoint-every 5 --threads "$T" --quiet "$@"
}

# the comparison recipe (one per network for Table I / III and the ablation): CMP_APG iterations of
# the distance target from the net's BC snapshot; $1 init, $2 out, then extra flags (--w-cartesian 1)
apg_cmp() {
  local init=$1 out=$2; shift 2
  local act=(); [ "$NOACT" = 1 ] && act=(--no-activation-checkpointing)
  apg "$init" "$out" --w-target 30 --target-form distance --max-steps "$CMP_APG" --val-every "$CMP_APG" \
    "${act[@]}" "$@"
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
  elmp evaluate --problems "$problems" --planner policy --checkpoint "$ck" --batch-size 16 --threads "$T" \
    --json "$M/$name.json" --records "$M/$name.records.jsonl" --quiet
}

stage_sets() {  # 100 problems per env: heldout (== reports/baselines' sample) and hard; and their
  # first halves, 50 per env (the sampler draws the same problems first), which score the comparison nets
  [ -f "$R/sets/heldout.json" ] && [ -f "$R/sets/hard.json" ] ||
    elmp benchmark-sets --out "$R/sets" --n-per-env 100 --sets heldout hard --workers 1 --quiet
  [ -f "$R/sets/heldout150.json" ] && [ -f "$R/sets/hard150.json" ] && return 0
  elmp benchmark-sets --out "$R/sets/half" --n-per-env 50 --sets heldout hard --workers 1 --quiet
  cp "$R/sets/half/heldout.json" "$R/sets/heldout150.json"
  cp "$R/sets/half/hard.json" "$R/sets/hard150.json"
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
  apg "$R/bc-elmp.pt" "$R/apg-elmp.pt"                                      # the long-BC candidate
  apg "$R/bc-elmp-$CMP_STEPS.pt" "$R/apg-elmp-$CMP_STEPS.pt"                 # squared target, 120 it.
  # then a target term whose gradient keeps its size near the goal (later flags win): 60 iterations
  # (shipped until 2026-12-13), then on to 100 and 140 (the shipped model: the best validation success)
  local d="$R/apgd-elmp-$CMP_STEPS" n
  for n in 60 100 140; do
    apg "$R/apg-elmp-$CMP_STEPS.pt" "$d.pt" --w-target 30 --target-form distance --max-steps $n --val-every 20
    snapshot_at "$d.pt" "$d-s$n.pt" $n
  done
  # Table I / III: one short recipe for every network
  apg_cmp "$R/bc-elmp-$CMP_STEPS.pt" "$R/apg30-elmp.pt"
  apg_cmp "$R/bc-elmp-$CMP_STEPS.pt" "$R/apgc30-elmp.pt" --w-cartesian 1    # APG-Cartesian
  apg_cmp "$R/bc-mpinets.pt" "$R/apg30-mpinets.pt"
  apg_cmp "$R/bc-bbox.pt" "$R/apg30-bbox.pt"
}

stage_ablation() {  # data size: BC on the first 1,000 / 4,000 tasks of the expert file (all: 13,248)
  for n in 1000 4000; do
    bc "$R/bc-elmp-d$n.pt" elmp "$CMP_STEPS" --data-limit "$n"
    apg_cmp "$R/bc-elmp-d$n.pt" "$R/apg30-elmp-d$n.pt"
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
  local H=$R/sets/heldout.json h=$R/sets/heldout150.json x=$R/sets/hard150.json
  evaluate elmp-bc "$R/bc-elmp.pt" "$H"
  evaluate elmp-apg "$R/apg-elmp.pt" "$H"
  evaluate elmp-bc-$CMP_STEPS "$R/bc-elmp-$CMP_STEPS.pt" "$H"
  evaluate elmp-apg-$CMP_STEPS "$R/apg-elmp-$CMP_STEPS.pt" "$H"
  evaluate elmp-apgd-$CMP_STEPS-s60 "$R/apgd-elmp-$CMP_STEPS-s60.pt" "$H"
  evaluate elmp-apgd-$CMP_STEPS-s100 "$R/apgd-elmp-$CMP_STEPS-s100.pt" "$H"
  evaluate elmp-apgd-$CMP_STEPS-s140 "$R/apgd-elmp-$CMP_STEPS-s140.pt" "$H"       # the shipped model
  # the comparison nets, on the 150-problem half; the 300-problem runs above are re-scored on it
  rescore "$h" elmp-bc-$CMP_STEPS elmp-apg-$CMP_STEPS elmp-apgd-$CMP_STEPS-s60 elmp-apgd-$CMP_STEPS-s100 elmp-apgd-$CMP_STEPS-s140
  evaluate elmp-apg30-150 "$R/apg30-elmp.pt" "$h"
  evaluate elmp-apgc30-150 "$R/apgc30-elmp.pt" "$h"
  for k in mpinets bbox; do
    evaluate $k-bc-150 "$R/bc-$k.pt" "$h"
    evaluate $k-apg30-150 "$R/apg30-$k.pt" "$h"
  done
  evaluate elmp-bc-$CMP_STEPS-hard150 "$R/bc-elmp-$CMP_STEPS.pt" "$x"        # Table III
  evaluate elmp-apg30-hard150 "$R/apg30-elmp.pt" "$x"
  evaluate bbox-bc-hard150 "$R/bc-bbox.pt" "$x"
  evaluate bbox-apg30-hard150 "$R/apg30-bbox.pt" "$x"
  for n in 1000 4000; do
    evaluate elmp-bc-d$n-150 "$R/bc-elmp-d$n.pt" "$h"
    evaluate elmp-apg30-d$n-150 "$R/apg30-elmp-d$n.pt" "$h"
  done
}

# re-score 300-problem runs on a subset of their problems from their per-problem records (the same
# trajectories, not re-planned): $1 problem file, then metrics names -> $M/NAME-150.json
rescore() {
  local problems=$1; shift
  python - "$problems" "$M" "$@" <<'EOF'
import json, sys
from elmp.evaluation.runner import read_records, subset_document, write_metrics
problems, m, names = sys.argv[1], sys.argv[2], sys.argv[3:]
ids = [p["id"] for p in json.load(open(problems))["problems"]]
for name in names:
    src = f"{m}/{name}.json"
    doc = subset_document(json.load(open(src)), read_records(f"{m}/{name}.records.jsonl"), ids, problems, src)
    write_metrics(f"{m}/{name}-150.json", doc)
EOF
}

# elmp report over the metrics files that exist: $1 out dir, then name=label pairs
report_of() {
  local out=$1 files=() labels=() pair; shift
  for pair in "$@"; do
    [ -f "$M/${pair%%=*}.json" ] && files+=("$M/${pair%%=*}.json") && labels+=("${pair#*=}")
  done
  [ ${#files[@]} -gt 0 ] && elmp report "${files[@]}" --labels "${labels[@]}" --out "$out"
}

stage_report() {
  local c=$CMP_STEPS
  # Tables I / II on the 300 problems: the ELMP net's runs and the classical baselines
  local b=() name
  for name in optimizer rrtconnect aitstar mpc; do b+=("../../baselines/$name=$name"); done
  report_of reports/reproduction/report elmp-bc-$c=elmp-bc-$c elmp-apg-$c=elmp-apg-$c \
    elmp-apgd-$c-s60=elmp-apgd-$c-s60 elmp-apgd-$c-s100=elmp-apgd-$c-s100 \
    elmp-apgd-$c-s140=elmp-apgd-$c-s140 elmp-bc=elmp-bc elmp-apg=elmp-apg "${b[@]}"
  # the comparison nets on the 150-problem half: Table I (the paper's rows: ELMP BC / APG / APG-Cartesian,
  # MπNets-style BC / APG),
  # Table III (point cloud vs bounding box, standard vs hard: one label per net for both sets) and
  # the data-size ablation
  report_of reports/reproduction/report150 \
    elmp-bc-$c-150=ELMP-BC elmp-apg30-150=ELMP-APG30 elmp-apgc30-150=ELMP-APG30-Cartesian \
    elmp-apgd-$c-s60-150="ELMP-APG (60 distance it.)" elmp-apgd-$c-s140-150="ELMP-APG (shipped, 140 distance it.)" \
    mpinets-bc-150=MPiNets-BC mpinets-apg30-150=MPiNets-APG30
  report_of reports/reproduction/report-tool \
    elmp-bc-$c-150=ELMP-BC elmp-bc-$c-hard150=ELMP-BC elmp-apg30-150=ELMP-APG30 elmp-apg30-hard150=ELMP-APG30 \
    bbox-bc-150=BBox-BC bbox-bc-hard150=BBox-BC bbox-apg30-150=BBox-APG30 bbox-apg30-hard150=BBox-APG30
  report_of reports/reproduction/report-data \
    elmp-bc-d1000-150=BC-d1000 elmp-apg30-d1000-150=APG30-d1000 elmp-bc-d4000-150=BC-d4000 \
    elmp-apg30-d4000-150=APG30-d4000 elmp-bc-$c-150=BC-all elmp-apg30-150=APG30-all
  # the data-size curve: success, env collision and within-1 cm vs expert trajectories, BC vs APG
  python - "$M" "$DATA" "$c" <<'EOF'
import json, os, sys
import h5py, matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
m, data, c = sys.argv[1], sys.argv[2], sys.argv[3]
with h5py.File(data, "r") as f:
    task = f["index"][:]
sizes = {"d1000": int((task < 1000).sum()), "d4000": int((task < 4000).sum()), "all": len(task)}
names = {"BC": {"d1000": "elmp-bc-d1000-150", "d4000": "elmp-bc-d4000-150", "all": f"elmp-bc-{c}-150"},
         "APG (30 it.)": {"d1000": "elmp-apg30-d1000-150", "d4000": "elmp-apg30-d4000-150", "all": "elmp-apg30-150"}}
keys = (("success_rate", "success %"), ("env_collision_rate", "env collision %"), ("position_within_1cm", "within 1 cm %"))
fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
curve = {}
for arm, files in names.items():
    pts = [(sizes[k], json.load(open(f"{m}/{v}.json"))) for k, v in files.items() if os.path.exists(f"{m}/{v}.json")]
    curve[arm] = [{"trajectories": n, **{k: d[k] for k, _ in keys}} for n, d in pts]
    for ax, (k, title) in zip(axes, keys):
        ax.plot([n for n, _ in pts], [100 * d[k] for _, d in pts], "o-", label=arm)
for ax, (_, title) in zip(axes, keys):
    ax.set_xscale("log"); ax.set_xlabel("expert trajectories"); ax.set_title(title); ax.grid(alpha=0.3)
axes[0].legend()
fig.suptitle("data size (150 held-out problems, BC 2,000 steps each)")
fig.tight_layout()
fig.savefig("reports/reproduction/data-size.png", dpi=110)
json.dump(curve, open("reports/reproduction/data-size.json", "w"), indent=1)
EOF
}

stages=("$@")
[ ${#stages[@]} -eq 0 ] && stages=(sets bc apg ablation transfer eval report)
for s in "${stages[@]}"; do
  declare -F "stage_$s" >/dev/null || { echo "unknown stage $s; known: sets bc apg ablation transfer eval report" >&2; exit 2; }
  say "stage $s"
  "stage_$s"
done
