#!/bin/bash
# The G1 student's ablations (README, "vision student"; ablations.py defines the variants): each variant
# trained from scratch on the local two-core cluster for SAMPLES env samples (default 60000, about
# 12 minutes each) with the PPO teacher's labels and the auxiliary task head, then 10 deterministic
# one-cycle episodes in the training look and 10 in the held-out rig look; then the loss curves per
# group (`dexray compare`) and the table (ablations.md / .json / .png). 16 runs: about 4 hours.
# usage: assets/studies/g1_student_ablations/run.sh OUT [SAMPLES]
set -euo pipefail
out=${1:?usage: run.sh OUT [SAMPLES]}
samples=${2:-60000}
here=$(dirname "$0")
teacher="$here/../../policies/g1_teacher_ppo.npz"
mkdir -p "$out/plots"
run() { ls -d "$out"/g1-student/*-abl-"$1" | tail -1; }
mapfile -t lines < <(python "$here/ablations.py" list)
for line in "${lines[@]}"; do
  read -r name overrides <<<"$line"
  dir=$(ls -d "$out"/g1-student/*-abl-"$name" 2>/dev/null | tail -1 || true)
  if [ -z "$dir" ]; then
    # shellcheck disable=SC2086  # the overrides are "--set K=V" words
    dexray g1 student train --teacher "$teacher" --run-root "$out" --set name="abl-$name" \
      --set student.aux=task --set dagger.capacity=200000 --set dagger.updates_per_batch=16 \
      --set checkpoint_dataset=false --set checkpoint_every=100 --set total_env_steps="$samples" \
      $overrides </dev/null
  elif [ ! -f "$dir/student.npz" ]; then  # interrupted: go on from its last checkpoint
    dexray g1 student train --resume "$dir" </dev/null
  fi
  for look in full rig; do
    [ -f "$out/eval-$name-$look.json" ] || dexray g1 student eval --policy "$(run "$name")/student.npz" \
      --episodes 10 --cycles 1 --dr "$look" --json "$out/eval-$name-$look.json" </dev/null
  done
done
curves() {  # PNG KEY VARIANT...
  local png=$1 key=$2
  shift 2
  local dirs=()
  for v in "$@"; do dirs+=("$(run "$v")"); done
  dexray compare "${dirs[@]}" --key "$key" --out "$out/plots/$png"
}
curves alpha_loss.png train/loss base alpha1
curves encoder_loss.png train/loss_student_driven base ssl
curves history_loss.png train/loss_student_driven mlp stack2 base stack8 lstm4 lstm8
curves dr_loss.png train/loss_student_driven base dr-none dr-no-material dr-no-lighting dr-no-extrinsics
curves workers_loss.png train/loss_student_driven w1 w2 w4 w8
python "$here/ablations.py" table "$out"
