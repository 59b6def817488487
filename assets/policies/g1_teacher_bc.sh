#!/bin/bash
# Reproduces assets/policies/g1_teacher_bc.npz: behaviour cloning of the scripted demonstrator from
# 48 DART data chunks (10 fresh-start episodes × 3 cycles each; the demonstrator's clean action is the
# label, the executed action carries Gaussian noise σ). About 50 min of one core for the data, 17 min
# for BC.
# usage: assets/policies/g1_teacher_bc.sh DATA_DIR [RUN_ROOT]
set -euo pipefail
data=${1:?usage: g1_teacher_bc.sh DATA_DIR [RUN_ROOT]}
runs=${2:-runs}
mkdir -p "$data"
chunk() {  # NAME NOISE SEED [OBJECTS]
  [ -f "$data/$1.npz" ] || dexray g1 teacher bcdata --out "$data/$1.npz" --episodes 10 --seed "$3" \
    --noise "$2" ${4:+--objects "$4"}
}
pools=("box,cylinder,bottle,spool" "box,can,tall_prism,spray_can" "box,hex_prism,cylinder,can" "box,bottle,spray_can,tall_prism")
for k in 0 1 2 3 4 5 6 7; do
  chunk "v2_dart01_c$k" 0.1 $((60000 + 1000 * k))
  chunk "v2_dart02_c$k" 0.2 $((70000 + 1000 * k))
  chunk "v3_dart01_c$k" 0.1 $((90000 + 1000 * k))
  chunk "v3_dart02_c$k" 0.2 $((100000 + 1000 * k))
  chunk "box_dart01_c$k" 0.1 $((120000 + 1000 * k)) "${pools[$((k % 4))]}"  # box in 3 of 4 episodes
  chunk "box_dart02_c$k" 0.2 $((130000 + 1000 * k)) "${pools[$((k % 4))]}"
done
args=()
for f in "$data"/v2_dart0*_c*.npz "$data"/v3_dart0*_c*.npz "$data"/box_dart0*_c*.npz; do args+=(--data "$f"); done
dexray g1 teacher bc "${args[@]}" --set name=bc-v3-box48 --set epochs=60 --set batch_size=256 --run-root "$runs"
echo "policy: $(ls -d "$runs"/g1/*-bc-v3-box48 | tail -1)/teacher.npz"
