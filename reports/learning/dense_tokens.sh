#!/usr/bin/env bash
# The thirteenth session's recovery round (reports/learning/recovery_round.sh: BC from round 9 on the
# labels of rounds 1-9 and the recovery labels of round 10) with denser scene tokens: 512 tokens (of
# the 2,048 scene points) and 8 neighbours per keypoint -- sizes that hold no weights, so it starts
# from round 9 as the control did. Judged on the 100 selection problems, paired with the control.
#   bash reports/learning/dense_tokens.sh [OUTDIR]      (NET="..." TAG=...: other sizes)
# Needs runs/distill/a (rounds 1-9) and runs/rec13 (round 10) from the earlier sessions. Resumable.
set -euo pipefail
cd "$(dirname "$0")/../.."
A=runs/distill/a; OUT=${1:-runs/dense14}; NET=${NET:-"n_tokens=512 neighbours=8"}; TAG=${TAG:-t512}
mkdir -p "$OUT"
old=(); for r in 1 2 3 4 5 6 7 8 9; do old+=("$A/labels-r$r.h5"); done
python -m elmp train-bc --data artifacts/expert-cpu.h5 --labels "${old[@]}" runs/rec13/labels-r10-rec.h5 --expert-weight 0 \
  --init "$A/student-r9.pt" --kind local --goal-q --network $NET --out "$OUT/student-$TAG.pt" --max-steps 2000 --lr 5e-5 \
  --lr-decay-steps 100000 --val-n 0 --checkpoint-every 250 --threads 2 --seed 10 --quiet
python -m elmp evaluate --planner network --checkpoint "$OUT/student-$TAG.pt" --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json "$OUT/sel-$TAG.json" --records "$OUT/sel-$TAG.records.jsonl" --quiet || [ $? -eq 3 ]
python -m elmp compare runs/rec13/sel-rec.records.jsonl "$OUT/sel-$TAG.records.jsonl" --labels rec13 "$TAG"
