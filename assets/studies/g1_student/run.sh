#!/bin/bash
# The G1 vision student distilled in phases (README, "vision student"), on the local two-core cluster,
# α = 0.5, 2 rendering workers × 2 envs, 32 steps per collection, the default 64 px CNN + 4-step stack:
# 1. the clone labels, 0–193k env samples with the defaults (20k-step aggregate, 4 updates per
#    collection), then to 458k with a 200k-step aggregate and 16 updates per collection (≈ 1 h 30 min);
# 2. from that student (--init-student): the PPO teacher labels and the auxiliary task-state head
#    (student.aux=task, weight 0.5) for 100 minutes (≈ 530k env samples at ≈ 90 per second);
# then evaluations of both students in the training and the rig look, and the phase plot.
# The shipped sittings ran phase 1 as three resumed sittings of one run with the same settings.
# usage: assets/studies/g1_student/run.sh OUT
set -euo pipefail
out=${1:?usage: run.sh OUT}
here=$(dirname "$0")
run() { ls -d "$out"/g1-student/*-"$1" | tail -1; }
big=(--set dagger.capacity=200000 --set dagger.updates_per_batch=16 --set checkpoint_dataset=false)
dexray g1 student train --teacher "$here/../../policies/g1_teacher_bc.npz" --run-root "$out" \
  --set name=phase1 --set total_env_steps=193000
dexray g1 student train --resume "$(run phase1)" --set total_env_steps=458000 "${big[@]}"
dexray g1 student train --teacher "$here/../../policies/g1_teacher_ppo.npz" --run-root "$out" \
  --init-student "$(run phase1)/student.npz" --set name=phase2-aux --set student.aux=task \
  --set total_env_steps=2000000 --set checkpoint_every=100 "${big[@]}" --max-minutes 100
for r in phase1 phase2-aux; do
  for look in full rig; do
    dexray g1 student eval --policy "$(run $r)/student.npz" --episodes 10 --dr $look --json "$out/eval-$r-$look.json"
  done
done
python "$here/phases.py" "$(run phase1)" "$(run phase2-aux)" --label "clone labels" \
  --label "PPO labels + aux head" --out "$out/phases.png"
