#!/bin/bash
# Issue 20 item 1: `s2e bench env` (30 obstacle + 8 pedestrian slots, 64x64 RGB-D) with the
# chassis tested against every slot (env.contact_nearest=0, the reference, first) and against
# the 4 nearest of each kind (the default), in one call; rows under $OUT/bench_env_k*.log.
# LEGGED=N (issue 18 item 6) then times the walking robots' hierarchy (10 steps of the
# shipped locomotion policy per nav-step) at N worlds, ROBOTS="quadruped humanoid" by default:
# $OUT/bench_env_legged_<robot>.log. KS="4" times only the default path.
BUDGET=${BUDGET:-300} source experiments/device/common.sh
for K in ${KS:-0 4}; do
  timeout $(left ${BENCH_S:-140}) $S2E bench env out_dir=/tmp/runs "worlds=${WORLDS:-[4096,8192]}" \
    env.contact_nearest=$K 2>&1 | grep -o '{.*}' | tee $OUT/bench_env_k$K.log | tee -a $L
  t bench_env_k$K
done
if [ -n "$LEGGED" ]; then
  for R in ${ROBOTS:-quadruped humanoid}; do
    timeout $(left 200) $S2E bench env out_dir=/tmp/runs "worlds=[$LEGGED]" split_timing=false \
      env.robot=$R env.locomotion=legged 2>&1 | grep -o '{.*}' \
      | tee $OUT/bench_env_legged_$R.log | tee -a $L
    t bench_env_legged_$R
  done
fi
