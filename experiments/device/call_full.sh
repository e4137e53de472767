#!/bin/bash
# Device calls of 2026-12-14: a long RAM-PPO run (Full) from the `small` BC policy of
# 2026-12-13 (carried), over two calls: STAGE=train starts it (checkpoints every 10
# iterations under /tmp/rl), STAGE=resume continues it on the warm machine for RL_MIN more
# minutes, then NavBench-MJX (full suite) of BC and Full with the expert beside them.
BUDGET=${BUDGET:-575} source experiments/device/common.sh
bc_policy
ARGS="policy=$POL out_dir=/tmp/rl name=full mode=ram envs=2048 iterations=100000 checkpoint_every=10 keep=1 ppo.minibatches=4 ppo.reward_scale=0.01 init_log_std=-2.0"
if [ "${STAGE:-train}" = train ]; then
  timeout $(left 570) $S2E finetune $ARGS max_minutes=${RL_MIN:-8.2} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t full
else
  R=$(ls -d /tmp/rl/full-* | head -1)
  timeout $(left 400) $S2E finetune $ARGS resume=$R max_minutes=${RL_MIN:-4.0} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t full_resume
fi
R=$(ls -d /tmp/rl/full-* | head -1); cp $R/metrics.jsonl $OUT/full_metrics.jsonl
if [ "${STAGE:-train}" != train ]; then
  timeout $(left 400) $S2E eval out_dir=/tmp/rl name=navbench --policy bc=$POL --policy full=$R references=expert plots_per_task=0 2>&1 | grep -v -i warp | grep -v "it/s" | tail -12 | tee -a $L; t eval
  E=$(ls -d /tmp/rl/navbench-* | head -1); cp $E/results.md $E/results.json $E/sr.png $OUT/ 2>/dev/null
fi
ls -la $OUT
