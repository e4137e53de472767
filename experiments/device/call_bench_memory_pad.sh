#!/bin/bash
# Issue 20.2 (2026-12-23): the H100 profile of the RAM-PPO update (command buffers off, so
# every fusion is named; results/gpu-2026-12-23/h100-profile-ppo/) spends about a third of
# the update in the decoder cross-attention's softmax, its masked backward (select_n) and row
# sums over [4096, 8, 16, 91] bf16 tensors, at about a quarter of HBM bandwidth. Two levers
# on them, each with the same outputs: finetune.memory_multiple=16 pads the memory with
# masked tokens to 96 (16-byte rows); finetune.static_mask=true drops the masked tokens of
# the fixed goal mode (none for goal both) and attends without a mask (no select, no mask
# in the buffer). `s2e bench ppo` at 4k worlds (`small`, cached frames, bf16, 32
# minibatches) for each row of ROWS in one call, the baseline first:
# static_mask is the default since 2026-12-23 (+12% on an H200): the default ROWS time it
# against the memory and mask as encoded; padding rows need it off:
#   W=.whlrl bash experiments/device/call_bench_memory_pad.sh
#   ROWS="memory_multiple=1 memory_multiple=16" EXTRA="finetune.static_mask=false" ...
# A row of several overrides joins them with commas (each under finetune.), e.g. the old
# defaults against the new ones:
#   ROWS="static_mask=false,env.camera.render_nearest=0 static_mask=true" ...
BUDGET=${BUDGET:-560} W=${W:-.whlrl} source experiments/device/common.sh
for R in ${ROWS:-static_mask=false static_mask=true}; do
  timeout $(left 200) $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 split_timing=false \
    finetune.ppo.minibatches=32 finetune.cache_frames=true finetune.dtype=bfloat16 \
    finetune.${R//,/ finetune.} ${EXTRA:-} 2>&1 | grep '^{' | grep -v '"stage"' \
    | sed "s/^/$R /" | tee -a $L
  t "bench ppo $R"
done
