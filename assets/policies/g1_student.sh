#!/bin/bash
# Reproduces assets/policies/g1_student.npz, the G1 vision student (64 px CNN, 4-step feature stack,
# auxiliary task-state head for training), distilled by DAgger + BC with α = 0.5 on the local two-core
# cluster (2 rendering workers × 2 envs, 32 steps per collection), in phases that each start from the
# previous phase's student (--init-student) or resume its run:
# 1. the clone's labels: 193k env samples with the defaults, then to 458k with a 200k-step aggregate and
#    16 updates per collection (about 1 h 30 min);
# 2. the PPO teacher's labels and the auxiliary head: 100 minutes (about 525k samples), then resumed for
#    36 minutes more (to 713k; the resume starts from an empty aggregate);
# 3. RSI on half of the episodes (DEMOS: 200 scripted cycles, recorded first if missing, about 6 min),
#    learner-side augmentation (4 px shifts, colour jitter 0.7), a 300k-step aggregate that is filled
#    to 30k before the first update, 12 updates per collection, 95 minutes.
# About 6 h of both cores in all. The student file is the last phase's student.npz.
# usage: assets/policies/g1_student.sh OUT [DEMOS]
set -euo pipefail
out=${1:?usage: g1_student.sh OUT [DEMOS]}
demos=${2:-$out/demos-200.npz}
here=$(dirname "$0")
run() { ls -d "$out"/g1-student/*-"$1" | tail -1; }
# phases 1 and 2 are the student study's (it also evaluates both and draws phases.png)
"$here/../studies/g1_student/run.sh" "$out"
dexray g1 student train --resume "$(run phase2-aux)" --max-minutes 36
[ -f "$demos" ] || dexray g1 teacher demos --out "$demos"
dexray g1 student train --teacher "$here/g1_teacher_ppo.npz" --run-root "$out" \
  --init-student "$(run phase2-aux)/student.npz" --set name=phase3-aug-rsi --set student.aux=task \
  --set env.demos="$demos" --set env.rsi_fraction=0.5 --set dagger.capacity=300000 \
  --set dagger.updates_per_batch=12 --set dagger.warmup_steps=30000 --set dagger.augment_shift_px=4 \
  --set dagger.augment_colour=0.7 --set checkpoint_dataset=false --set checkpoint_every=100 \
  --set total_env_steps=3000000 --max-minutes 95
echo "student: $(run phase3-aug-rsi)/student.npz"
