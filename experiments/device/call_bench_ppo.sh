#!/bin/bash
# Device call (2026-12-14): `s2e bench ppo` at 4k worlds, the baseline (full encode, float32)
# against the rollout feature cache and against cache + bf16 compute, in one call. 16
# minibatches per epoch (8k samples) on a 139 GB card, 32 on an 80 GB one.
BUDGET=${BUDGET:-580} source experiments/device/common.sh
GB=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -1)
MB=${MB:-$([ "$GB" -gt 100000 ] && echo 16 || echo 32)}
for V in "false float32" "true float32" "true bfloat16"; do
  set -- $V
  timeout $(left 188) $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 finetune.ppo.minibatches=$MB finetune.cache_frames=$1 finetune.dtype=$2 2>&1 | grep '^{' | sed "s/^/cache_frames=$1 dtype=$2 /" | tee -a $L
  t "bench cache=$1 dtype=$2"
done
