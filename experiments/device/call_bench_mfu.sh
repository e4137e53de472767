#!/bin/bash
# Device call (2026-12-14, fifth session): the two MFU targets in one call. `paper` AGDM step
# in bf16 at batch 256 (the paper's) and 128 against the 24.5% of batch 64; then
# `s2e bench ppo` at 4k worlds (cache + bf16, the fastest variant) with its rollout and
# update MFU (counted model FLOPs / time / the card's peak). PPO= (empty) skips the PPO bench.
BUDGET=${BUDGET:-580} source experiments/device/common.sh
GB=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -1)
MB=${MB:-$([ "$GB" -gt 100000 ] && echo 16 || echo 32)}
for B in ${BATCHES:-256 128}; do
  timeout $(left 170) $S2E bench pretrain out_dir=/tmp/runs models=paper batch_sizes=$B dtypes=bfloat16 steps=10 2>&1 | grep '^{' | tee -a $L
  t "bench pretrain paper bs$B"
done
[ -n "${PPO-1}" ] && timeout $(left 230) $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 finetune.ppo.minibatches=$MB finetune.cache_frames=true finetune.dtype=bfloat16 2>&1 | grep '^{' | tee -a $L
t "bench ppo 4k cache bf16"
