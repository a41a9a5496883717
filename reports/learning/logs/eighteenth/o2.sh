#!/usr/bin/env bash
# O2: the teacher sees what the student sees. The round-6 student's states (the same seeds as labels-a/b and
# labels-val) labelled by the policy whose projection keeps clear of the network's own observation cloud
# (--clearance-cloud-points 0) instead of a 16,384-point dense cloud; then n2's recipe on them.
set -euo pipefail
cd /work/main
export PYTHONPATH=/tmp/snap18b/src PATH=/work/main/.venv/bin:$PATH
O=runs/r18; T=${THREADS:-1}
for s in a:40000:3072 b:41000:3072 val:45000:384; do
  IFS=: read n seed cnt <<< "$s"
  elmp teacher-labels --checkpoint runs/r16/round6.pt --n $cnt --seed $seed --threads $T --clearance-cloud-points 0 \
    --out $O/labels-obs-$n.h5 --quiet
done
while pgrep -f "runs/r18/transfer.sh" > /dev/null; do T=1; break; done
elmp train-bc --data artifacts/expert-cpu.h5 --labels $O/labels-obs-a.h5 $O/labels-obs-b.h5 --expert-weight 0 \
  --init runs/r16/round6.pt --kind local --goal-q --out $O/student-o2.pt --max-steps 2500 --lr 1e-3 \
  --lr-decay 0.5 --lr-decay-steps 500 --val-n 0 --checkpoint-every 500 --threads 2 --seed 10 --quiet \
  --network exact_clearance=true jacobian_head=true push_hidden=64 push_scale=0.1 push_normal=true
python /tmp/snap18b/reports/learning/label_error.py $O/labels-obs-val.h5 $O/student-o2.pt reports/learning/checkpoints/n2-seventeenth.pt src/elmp/checkpoints/elmp-cpu.pt
python /tmp/snap18b/reports/learning/label_error.py runs/r15/labels-val.h5 $O/student-o2.pt
elmp evaluate --planner network --checkpoint $O/student-o2.pt --problems runs/sel100.json --batch-size 20 \
  --threads 2 --json $O/sel-o2.json --records $O/sel-o2.records.jsonl --quiet || [ $? -eq 3 ]
elmp compare runs/r16/sel-j1.records.jsonl $O/sel-o2.records.jsonl --labels j1 o2
elmp compare runs/r17/sel-n2.records.jsonl $O/sel-o2.records.jsonl --labels n2 o2
