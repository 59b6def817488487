#!/bin/bash
# Reproduces assets/policies/g1_teacher_bc.npz: behaviour cloning of the scripted demonstrator from
# 64 DART data chunks of 10 fresh-start episodes each (the demonstrator's clean action is the label, the
# executed action carries Gaussian noise σ): 48 of 3 cycles per episode and 16 of 6, so that the clone also
# sees the loop's mirrored visits (from the fourth cycle on, each table's free spot is the other side).
# About 1 h of one core for the data, 25 min for BC.
# POOL=cylinder,cylinder#2,cylinder#3 gives every chunk that object pool instead (the generalisation
# study's cylinder-only teacher, run bc-v4-long64-pool); chunks already in DATA_DIR are kept, so several
# copies of this script can fill one DATA_DIR in parallel (JOBS=2 JOB=0|1: every second chunk each, no BC).
# usage: [POOL=a,b,c] [JOBS=n JOB=k] assets/policies/g1_teacher_bc.sh DATA_DIR [RUN_ROOT]
set -euo pipefail
data=${1:?usage: [POOL=a,b,c] [JOBS=n JOB=k] g1_teacher_bc.sh DATA_DIR [RUN_ROOT]}
runs=${2:-runs}
jobs=${JOBS:-1}
job=${JOB:-0}
n=0
mkdir -p "$data"
chunk() {  # NAME NOISE SEED CYCLES [OBJECTS]
  n=$((n + 1))
  [ $(((n - 1) % jobs)) -eq "$job" ] || return 0
  local pool=${POOL:-${5:-}}
  [ -f "$data/$1.npz" ] || dexray g1 teacher bcdata --out "$data/$1.npz" --episodes 10 --seed "$3" \
    --noise "$2" --cycles "$4" ${pool:+--objects "$pool"}
}
pools=("box,cylinder,bottle,spool" "box,can,tall_prism,spray_can" "box,hex_prism,cylinder,can" "box,bottle,spray_can,tall_prism")
for k in 0 1 2 3 4 5 6 7; do
  chunk "v2_dart01_c$k" 0.1 $((60000 + 1000 * k)) 3
  chunk "v2_dart02_c$k" 0.2 $((70000 + 1000 * k)) 3
  chunk "v3_dart01_c$k" 0.1 $((90000 + 1000 * k)) 3
  chunk "v3_dart02_c$k" 0.2 $((100000 + 1000 * k)) 3
  chunk "box_dart01_c$k" 0.1 $((120000 + 1000 * k)) 3 "${pools[$((k % 4))]}"  # box in 3 of 4 episodes
  chunk "box_dart02_c$k" 0.2 $((130000 + 1000 * k)) 3 "${pools[$((k % 4))]}"
  long_pool=$([ $((k % 2)) -eq 1 ] && echo "${pools[$((k % 4))]}" || true)  # odd chunks: the box pools
  chunk "long_dart01_c$k" 0.1 $((140000 + 1000 * k)) 6 "$long_pool"
  chunk "long_dart02_c$k" 0.2 $((150000 + 1000 * k)) 6 "$long_pool"
done
[ "$jobs" -eq 1 ] || exit 0
name=bc-v4-long64${POOL:+-pool}
args=()
for f in "$data"/{v2,v3,box,long}_dart0*_c*.npz; do args+=(--data "$f"); done
dexray g1 teacher bc "${args[@]}" --set name=$name --set epochs=60 --set batch_size=256 --run-root "$runs"
echo "policy: $(ls -d "$runs"/g1/*-$name | tail -1)/teacher.npz"
