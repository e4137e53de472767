#!/bin/bash
# Issue 20.3, profile first (2026-12-23): `s2e bench pretrain` of the `paper` model in bf16 at
# batch B (default 64) with a jax.profiler trace of one timed step; experiments/profile_summary.py
# turns it into a table of device time per op kind and the costliest single instructions.
#   W=.whlrl bash experiments/device/call_profile_pretrain.sh      # B=128 for the next batch
# $OUT: log.txt (the bench row), profile.md, the optimised HLO (gzipped).
BUDGET=${BUDGET:-560} W=${W:-.whlrl} source experiments/device/common.sh
timeout $(left 330) $S2E bench pretrain out_dir=/tmp/runs models=paper batch_sizes=${B:-64} dtypes=bfloat16 steps=10 profile_dir=/tmp/profpt ${EXTRA:-} 2>&1 | grep -e '^{' -e 'bench pretrain:' | tee -a $L
t bench_profile
python3 -m experiments.profile_summary /tmp/profpt top=40 out=$OUT/profile.md out_dir=/tmp/runs | tail -90
gzip -c $(find /tmp/profpt -name step.hlo.txt | head -1) > $OUT/step.hlo.txt.gz
t summary
