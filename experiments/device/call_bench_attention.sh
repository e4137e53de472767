#!/bin/bash
# Issues 20.2 / 20.3, the lever the 2026-12-22 profile ranks first: fused attention. In one
# call, before and after on the same card: `s2e bench ppo` at 4k worlds (`small`, cached
# frames, bf16) with Flax's attention and with cuDNN's fused kernel (`finetune.attention=`,
# same parameters), then `s2e bench pretrain` of `paper` in bf16 at batch 64 both ways.
# Written 2026-12-22 (thirty-seventh session), not run yet.
#   W=.whlrl bash experiments/device/call_bench_attention.sh
# $OUT: log.txt with one JSON row per measurement.
BUDGET=${BUDGET:-580} W=${W:-.whlrl} source experiments/device/common.sh
GB=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -1)
MB=${MB:-$([ "$GB" -gt 100000 ] && echo 16 || echo 32)}
for A in flax cudnn; do
  timeout $(left 170) $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 split_timing=false finetune.ppo.minibatches=$MB finetune.cache_frames=true finetune.dtype=bfloat16 finetune.attention=$A 2>&1 | grep '^{' | grep -v '"stage"' | sed "s/^/attention=$A /" | tee -a $L
  t "bench ppo attention=$A"
done
for A in flax cudnn; do
  timeout $(left 110) $S2E bench pretrain models=paper batch_sizes=64 dtypes=bfloat16 steps=10 attention=$A out_dir=/tmp/bpre 2>&1 | grep '^{' | sed "s/^/attention=$A /" | tee -a $L
  t "bench pretrain attention=$A"
done
