#!/bin/bash
# Issue 20.2, profile first (2026-12-22): `s2e bench ppo` at 4k worlds (`small`, cached frames,
# bf16, 32 minibatches on an 80 GB card) with a jax.profiler trace of one timed iteration;
# experiments/profile_summary.py turns it into a table of device time per op on the machine.
# $OUT: log.txt (the bench row), profile.md (the tables: per op kind, and the costliest
# single instructions with their JAX source), the optimised HLO, the trace if small enough.
BUDGET=${BUDGET:-560} W=${W:-.whlrl} source experiments/device/common.sh
GB=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -1)
MB=${MB:-$([ "$GB" -gt 100000 ] && echo 16 || echo 32)}
timeout $(left 300) $S2E bench ppo out_dir=/tmp/runs worlds=4096 iterations=2 finetune.ppo.minibatches=$MB finetune.cache_frames=true finetune.dtype=bfloat16 profile_dir=/tmp/prof ${EXTRA:-} 2>&1 | grep '^{' | tee -a $L
t bench_profile
python3 -m experiments.profile_summary /tmp/prof top=40 out=$OUT/profile.md out_dir=/tmp/runs | tail -90
gzip -c $(find /tmp/prof -name iteration.hlo.txt | head -1) > $OUT/iteration.hlo.txt.gz
F=$(find /tmp/prof -name '*.trace.json.gz' | head -1); ls -la $(dirname $F) | tee -a $L
[ $(stat -c %s $F) -lt 15000000 ] && cp $F $OUT/
t summary
