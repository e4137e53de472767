#!/bin/bash
# Issue 20.2, the lever the 2026-12-22 profile leaves: fewer, larger minibatches. The paper
# updates 4 minibatches of 512 per epoch (64 envs x 32 steps); the 25k bench row uses 32 of
# 4,096 at 4k worlds (160 updates per iteration, 6.3 s of its 9.8 s, 7% MFU), chosen on
# 2026-12-13 when 4 minibatches ran out of memory before the feature cache and bf16. One call,
# the same card: `s2e bench ppo` at 4k worlds (`small`, cached frames, bf16), MB=32 (the
# baseline) then 16, 8 and 4 minibatches per epoch (the training runs use 4 at 2k worlds).
# Written 2026-12-22 (thirty-ninth session), not run yet.
#   W=.whlrl bash experiments/device/call_bench_minibatch.sh
# $OUT: log.txt with one JSON row per minibatch count (an out-of-memory count prints none).
BUDGET=${BUDGET:-580} W=${W:-.whlrl} source experiments/device/common.sh
for MB in ${MBS:-32 16 8 4}; do
  timeout $(left 150) $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 split_timing=false finetune.ppo.minibatches=$MB finetune.cache_frames=true finetune.dtype=bfloat16 2>&1 | grep -e '^{' -e 'rror' | grep -v '"stage"' | sed "s/^/minibatches=$MB /" | tee -a $L
  t "bench ppo minibatches=$MB"
done
