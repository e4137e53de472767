#!/bin/bash
# Issue 19, 2026-12-16, after call_styles.sh on the warm machine (its data in /tmp/data, the wide
# BC in /tmp/bc_wide.msgpack). The narrow BC of STAGE=1 stopped at its time box (1,439 of 2,500
# steps, not annealed) while the wide one ran all 2,500 on the warm machine: retrain the
# narrow BC for the same 2,500 steps (bc_narrow2), NavBench-MJX held-out narrow2 vs wide with
# the paired test, then RAM-PPO from narrow2 (mixed tasks, layouts refreshed every iteration,
# init_log_std -2, reward scale 0.01, 4 minibatches; RL_MIN time box) and held-out BC vs Full.
BUDGET=${BUDGET:-560} W=.whl source experiments/device/common.sh
SRC=$(ls -d /tmp/data/narrow-*/MANIFEST.json | xargs -n1 dirname | paste -sd,)
timeout $(left 150) $S2E pretrain --preset small name=bc-narrow2 out_dir=/tmp/runs data.sources=$SRC steps=2500 max_minutes=2.0 warmup=200 log_every=100 checkpoint_every=1000 eval_every=1000 eval_batches=4 2>&1 | grep -v -i warp | grep -v "it/s" | tail -3 | tee -a $L; t pretrain_narrow2
P=$(ls -d /tmp/runs/bc-narrow2-* | tail -1); grep eval/ $P/metrics.jsonl | tail -1 | tee -a $L
$S2E export $P out=/tmp/bc_narrow2.msgpack 2>&1 | tail -1 | tee -a $L
ev() {  # ev NAME A=PATH B=PATH
  timeout $(left 100) $S2E eval out_dir=/tmp/rl name=$1 --policy $2 --policy $3 references= plots_per_task=0 2>&1 | grep -v -i warp | grep -v "it/s" | grep "^|" | tee -a $L
  E=$(ls -d /tmp/rl/$1-* | tail -1); python3 -m experiments.paired_success $E/episodes.jsonl a=${2%%=*} b=${3%%=*} out_dir=/tmp/rl out=$OUT/paired_$1.md 2>&1 | tail -7 | tee -a $L; t $1; }
ev styles2 bc_narrow2=/tmp/bc_narrow2.msgpack bc_wide=/tmp/bc_wide.msgpack
timeout $(left 260) $S2E finetune policy=/tmp/bc_narrow2.msgpack out_dir=/tmp/rl name=full mode=ram envs=2048 iterations=100000 max_minutes=${RL_MIN:-3.3} checkpoint_every=1000 keep=1 ppo.minibatches=4 ppo.reward_scale=0.01 init_log_std=-2 env.task=mixed 2>&1 | grep -v -i warp | grep -v "it/s" | tail -2 | tee -a $L; t finetune
R=$(ls -d /tmp/rl/full-* | tail -1); cp $R/metrics.jsonl $OUT/rl_metrics.jsonl
ev rl bc=/tmp/bc_narrow2.msgpack full=$R
$S2E export $R out=/tmp/full.msgpack 2>&1 | tail -1; split -b 15M /tmp/full.msgpack $OUT/full.part-
ls -la $OUT
