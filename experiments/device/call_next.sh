#!/bin/bash
# Prepared for the next session's first device call (not run yet): the rollout feature
# cache against the full encode at 4k worlds (same machine, same call), then BC vs Full from
# a fresh `small` BC policy. Stage time boxes leave room for setup + compile (>100 s each at
# 2k-4k worlds: a 100 s box printed nothing on 2026-12-13).
source experiments/device/common.sh
for C in true false; do
  timeout 200 $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 finetune.ppo.minibatches=16 finetune.cache_frames=$C 2>&1 | grep '^{' | sed "s/^/cache_frames=$C /" | tee -a $L
done
# second call: bash experiments/device/call_bc.sh, then
#   python3 -m experiments.bc_vs_full policy=/tmp/bc_small.msgpack out_dir=/tmp/runs \
#       methods=full,decft,ppo-scratch minutes=8
