#!/bin/bash
# Device call 3 (2026-12-13, third session): RAM-PPO from the same BC policy with the
# exploration std at init lowered (init_log_std=-2, sigma 0.14 instead of 1), reward scale
# 0.01; NavBench-MJX of BC and it; then `s2e bench ppo` at 4k worlds, 16 minibatches, split.
set -x
W=${W:-.whlmin}
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site $W/*.whl
export PYTHONPATH=$PWD:/tmp/site PYTHONUNBUFFERED=1 S2E_QUIET=1 JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
S2E="python3 -m s2e_jax.cli"; L=$OUT/log.txt
END=$(( $(date +%s) + ${BUDGET:-540} ))
left() { local r=$(( END - $(date +%s) )); [ $r -lt $1 ] && echo $r || echo $1; }
t() { echo "== $1: $(( $(date +%s) - T0 )) s" | tee -a $L; T0=$(date +%s); }
nvidia-smi --query-gpu=name,memory.total --format=csv >> $L; T0=$(date +%s)
POL=/tmp/bc_small.msgpack
[ -f $POL ] && echo "policy: warm machine" | tee -a $L || { cat experiments/device/bc_small.part-* > $POL; echo "policy: carried parts" | tee -a $L; }
timeout $(left 240) $S2E finetune policy=$POL out_dir=/tmp/rl name=full-std mode=ram envs=2048 iterations=100000 max_minutes=${RL_MIN:-3.0} checkpoint_every=1000 keep=1 ppo.minibatches=4 ppo.reward_scale=0.01 init_log_std=-2.0 2>&1 | grep -v -i warp | grep -v "it/s" | tail -3 | tee -a $L; t full-std
R=$(ls -d /tmp/rl/full-std-* | head -1); cp $R/metrics.jsonl $OUT/full-std_metrics.jsonl
timeout $(left 150) $S2E eval out_dir=/tmp/rl name=navbench --policy bc=$POL --policy full-std=$R references=expert plots_per_task=0 2>&1 | grep -v -i warp | grep -v "it/s" | tail -12 | tee -a $L; t eval
E=$(ls -d /tmp/rl/navbench-* | head -1); cp $E/results.md $E/results.json $E/sr.png $OUT/ 2>/dev/null
R=$(left 200); [ $R -gt 80 ] && timeout $R $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 finetune.ppo.minibatches=16 2>&1 | grep '^{' | tee -a $L; t bench_ppo
ls -la $OUT
