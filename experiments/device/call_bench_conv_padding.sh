#!/bin/bash
# Issue 20.3 (2026-12-23): the H100 profile of the `paper` pretraining step shows XLA copying
# every stride-2 convolution's input into a padded buffer (`loop_pad_fusion`, e.g.
# bf16[768, 257, 257, 3] and [768, 129, 129, 64]; 3.3 ms of the 74.5 ms step): SAME padding
# of a stride-2 3x3 convolution is asymmetric (none before, one after), which cuDNN does not
# take. model.conv_padding=symmetric pads one pixel on each side (the same map sizes, padded
# inside cuDNN). `s2e bench pretrain` of `paper` in bf16 at batch B (default 64) for each
# PADS value in one call, same (the baseline) first; ACCUM=4 with B=256 for the paper's batch.
#   W=.whlrl bash experiments/device/call_bench_conv_padding.sh    # PADS="same symmetric"
# EACH: each row's time box (default 260 s; batch 256 whole on an H200 needs more:
#   B=256 PADS=symmetric EACH=540 BUDGET=560)
BUDGET=${BUDGET:-560} W=${W:-.whlrl} source experiments/device/common.sh
for P in ${PADS:-same symmetric}; do
  timeout $(left ${EACH:-260}) $S2E bench pretrain out_dir=/tmp/runs models=paper batch_sizes=${B:-64} \
    dtypes=bfloat16 steps=10 conv_padding=$P accum_steps=${ACCUM:-1} ${EXTRA:-} 2>&1 \
    | grep -e '^{' -e 'bench pretrain:' | tee -a $L
  t "bench pretrain conv_padding=$P"
done
