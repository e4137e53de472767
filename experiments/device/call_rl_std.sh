#!/bin/bash
# Device call 3 (2026-12-13, third session): RAM-PPO from the same BC policy with the
# exploration std at init lowered (init_log_std=-2, sigma 0.14 instead of 1), reward scale
# 0.01; NavBench-MJX of BC and it; then `s2e bench ppo` at 4k worlds, 16 minibatches, split.
BUDGET=${BUDGET:-540} source experiments/device/common.sh
bc_policy
timeout $(left 240) $S2E finetune policy=$POL out_dir=/tmp/rl name=full-std mode=ram envs=2048 iterations=100000 max_minutes=${RL_MIN:-3.0} checkpoint_every=1000 keep=1 ppo.minibatches=4 ppo.reward_scale=0.01 init_log_std=-2.0 2>&1 | grep -v -i warp | grep -v "it/s" | tail -3 | tee -a $L; t full-std
R=$(ls -d /tmp/rl/full-std-* | head -1); cp $R/metrics.jsonl $OUT/full-std_metrics.jsonl
timeout $(left 150) $S2E eval out_dir=/tmp/rl name=navbench --policy bc=$POL --policy full-std=$R references=expert plots_per_task=0 2>&1 | grep -v -i warp | grep -v "it/s" | tail -12 | tee -a $L; t eval
E=$(ls -d /tmp/rl/navbench-* | head -1); cp $E/results.md $E/results.json $E/sr.png $OUT/ 2>/dev/null
R=$(left 200); [ $R -gt 80 ] && timeout $R $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 finetune.ppo.minibatches=16 2>&1 | grep '^{' | tee -a $L; t bench_ppo
ls -la $OUT
