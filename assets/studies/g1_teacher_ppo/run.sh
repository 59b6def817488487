#!/bin/bash
# The G1 teacher's PPO study (README, "PPO study"), on the local two-core cluster:
# * scaling: PPO fine-tuning of a clone (g1_teacher_finetune.yaml, 100k env steps) on 1, 2, 4 and 8
#   rollout workers with 8 envs in all, so every run has the same PPO batch (64 steps per env);
# * RSI ablation: the 2-worker run again without RSI (fresh starts only), and once more with seed 1;
# * action ablation: PPO from scratch (the paper's settings, RSI) with delta and with absolute actions,
#   and the delta run again without RSI;
# then a deterministic 60-episode evaluation of each fine-tuned teacher and the comparison plots.
# About 1 h 40 min of both cores.
# usage: assets/studies/g1_teacher_ppo/run.sh CLONE_RUN DEMOS OUT   (CLONE_RUN: a `dexray g1 teacher bc` run)
set -euo pipefail
clone=${1:?usage: run.sh CLONE_RUN DEMOS OUT}
demos=${2:?usage: run.sh CLONE_RUN DEMOS OUT}
out=${3:?usage: run.sh CLONE_RUN DEMOS OUT}
config=$(dirname "$0")/../../configs/g1_teacher_finetune.yaml
mkdir -p "$out/plots"
train() { dexray g1 teacher train --run-root "$out" --set env.demos="$demos" "$@"; }  # a later --set wins
finetune() {  # NAME WORKERS [more --set]
  local name=$1 w=$2
  shift 2
  train --config "$config" --init-bc "$clone/bc.pt" --set name="$name" --set steps_per_iteration=64 \
    --set num_workers="$w" --set envs_per_worker=$((8 / w)) "$@"
}
for w in 1 2 4 8; do finetune "w$w-rsi" "$w"; done
finetune w2-norsi 2 --set env.demos=
finetune w2-rsi-seed1 2 --set seed=1
scratch() { train --set num_workers=2 --set envs_per_worker=4 --set total_env_steps=150000 --set eval_episodes=8 "$@"; }
for mode in delta absolute; do scratch --set name="scratch-$mode" --set env.action_mode="$mode"; done
scratch --set name=scratch-delta-norsi --set env.action_mode=delta --set env.demos=  # RSI ablation from scratch
run() { ls -d "$out"/g1/*-"$1" | tail -1; }
for r in w1-rsi w2-rsi w4-rsi w8-rsi w2-norsi w2-rsi-seed1; do
  dexray g1 teacher eval --policy "$(run $r)/teacher.npz" --episodes 60 --workers 2 --json "$out/eval-$r.json"
done
dexray compare "$(run w1-rsi)" "$(run w2-rsi)" "$(run w4-rsi)" "$(run w8-rsi)" --key episode/cycle_success \
  --out "$out/plots/scaling_success.png" --json "$out/scaling.json"
dexray compare "$(run w2-rsi)" "$(run w2-norsi)" --key episode/cycle_success --out "$out/plots/rsi_success.png"
dexray compare "$(run scratch-delta)" "$(run scratch-absolute)" --out "$out/plots/actions_return.png"
dexray compare "$(run scratch-delta)" "$(run scratch-delta-norsi)" --key episode/stage_reached_mean \
  --out "$out/plots/rsi_scratch_stage.png"
