#!/bin/bash
# Reproduces assets/policies/g1_teacher_ppo.npz: KL-limited PPO with RSI fine-tuning the behaviour-cloned
# teacher (assets/policies/g1_teacher_bc.sh makes BC_RUN, run bc-v4-long64) for 200k env steps on the
# local two-core cluster with assets/configs/g1_teacher_finetune.yaml: 512 steps per env and iteration,
# so that a PPO batch holds 4096 steps of the 2 workers × 4 envs (the study's 64-step batches of 512
# gave fine-tunes that went either way with the seed). The shipped file's recorded command gives the same
# configuration with an explicit --set steps_per_iteration=512. The RSI demonstrations are recorded first if
# DEMOS does not exist (200 scripted cycles, about 6 min of one core); PPO takes about 7 min of both cores.
# The shipped file is seed 0; seed 1 (SEED=1) was measured as well (assets/policies/README.md).
# usage: [SEED=s] assets/policies/g1_teacher_ppo.sh BC_RUN DEMOS [RUN_ROOT]
set -euo pipefail
bc=${1:?usage: [SEED=s] g1_teacher_ppo.sh BC_RUN DEMOS [RUN_ROOT]}
demos=${2:?usage: [SEED=s] g1_teacher_ppo.sh BC_RUN DEMOS [RUN_ROOT]}
runs=${3:-runs}
seed=${SEED:-0}
config=$(dirname "$0")/../configs/g1_teacher_finetune.yaml
[ -f "$demos" ] || dexray g1 teacher demos --out "$demos"
dexray g1 teacher train --config "$config" --run-root "$runs" --init-bc "$bc/bc.pt" --demos "$demos" \
  --set name=ft-big-seed$seed --set total_env_steps=200000 --set seed="$seed"
echo "policy: $(ls -d "$runs"/g1/*-ft-big-seed"$seed" | tail -1)/teacher.npz"
