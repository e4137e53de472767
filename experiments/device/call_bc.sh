#!/bin/bash
# Device call 1 (2026-12-13, third session): loader throughput on the machine's CPUs, expert
# data (four tasks), `small` BC pretraining (time-boxed, index frames), export; the policy
# comes back in 15 MB parts (the 16 MiB per-file limit). Stages share a 570 s deadline.
# PRE_MIN time-boxes pretraining, STEPS sets its cosine schedule's length: the 2026-12-13 BC
# (PRE_MIN=2.6, STEPS=6000) stopped at step 1,519 with lr still 0.88 x peak, never annealed;
# pick STEPS to what PRE_MIN fits (about 10 steps/s with 0 loader workers then). BENCH=
# (empty) skips the loader and PPO benchmarks; STATS=1 adds experiments/mixture_stats.py of
# the new policy, EVAL=1 its NavBench-MJX (full suite, most likely); PRE_EXTRA adds pretrain overrides (e.g. data.goal_max=40, the old goal
# range). A later call_full.sh on the warm machine finetunes this policy (/tmp).
BUDGET=${BUDGET:-570} source experiments/device/common.sh
[ -n "${BENCH-1}" ] && timeout $(left 45) $S2E bench data out_dir=/tmp/runs workers=0,8 loader.batch_size=256 loader.threads=16 batches=10 trajectories=60 steps=120 2>&1 | grep '^{' | tee -a $L; t bench_data
timeout $(left 110) $S2E collect out=/tmp/data/a tasks=empty,both episodes_per_task=256 worlds=256 steps=200 overwrite=true 2>&1 | grep -v -i warp | grep -v "it/s" | tail -3 | tee -a $L; t collect_a
timeout $(left 100) $S2E collect out=/tmp/data/b tasks=obstacle,pedestrian episodes_per_task=256 worlds=256 steps=200 overwrite=true 2>&1 | grep -v -i warp | grep -v "it/s" | tail -3 | tee -a $L; t collect_b
SRC=$(ls -d /tmp/data/*/MANIFEST.json 2>/dev/null | xargs -n1 dirname | paste -sd,); echo "sources: $SRC" | tee -a $L
PT=$(awk "BEGIN{print int(${PRE_MIN:-2.6}*60+80)}")  # the time box plus setup, compile, final eval
timeout $(left $PT) $S2E pretrain --preset small out_dir=/tmp/runs data.sources=$SRC steps=${STEPS:-6000} max_minutes=${PRE_MIN:-2.6} ${PRE_EXTRA:-} warmup=200 log_every=100 checkpoint_every=1000 eval_every=1000 eval_batches=4 2>&1 | grep -v -i warp | grep -v "it/s" | tail -6 | tee -a $L; t pretrain
P=$(ls -d /tmp/runs/pretrain-* | head -1); cp $P/metrics.jsonl $OUT/pretrain_metrics.jsonl
$S2E export $P out=/tmp/bc_small.msgpack 2>&1 | tail -1 | tee -a $L; t export
split -b 15M /tmp/bc_small.msgpack $OUT/bc_small.part-
[ -n "${STATS:-}" ] && timeout $(left 120) python3 -m experiments.mixture_stats policy=bc=/tmp/bc_small.msgpack steps=0,20 out_dir=/tmp/rl out=$OUT/mixture_stats.md 2>&1 | tail -10 | tee -a $L && t stats
[ -n "${EVAL:-}" ] && timeout $(left 150) $S2E eval out_dir=/tmp/rl name=navbench --policy bc=/tmp/bc_small.msgpack references= plots_per_task=0 2>&1 | grep -v -i warp | grep -v "it/s" | tail -8 | tee -a $L && cp $(ls -d /tmp/rl/navbench-* | tail -1)/results.md $OUT/navbench_bc.md && t eval
R=$(left 200); [ -n "${BENCH-1}" ] && [ $R -gt 70 ] && timeout $R $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 split_timing=false finetune.ppo.minibatches=4 2>&1 | grep '^{' | tee -a $L; t bench_ppo
ls -la $OUT
