#!/bin/bash
# Issue 20.3, profile first (2026-12-23): `s2e bench pretrain` of the `paper` model in bf16 at
# batch B (default 64) with a jax.profiler trace of one timed step, for each NORMS value of
# model.norm_dtype in one call (float32: the CNN's GroupNorm writes float32 maps, the code
# before 2026-12-23, first as the baseline; compute: bf16 maps, the default since);
# experiments/profile_summary.py turns each trace into a table of device time per op kind and
# the costliest single instructions.
#   W=.whlrl bash experiments/device/call_profile_pretrain.sh     # B=128, NORMS=compute, ...
#   B=256 ACCUM=4 W=.whlrl bash experiments/device/call_profile_pretrain.sh   # the paper's
#   batch as 4 accumulated microbatches of 64 (pretrain accum_steps), at batch 64's compile
# $OUT: log.txt (the bench rows), profile_<norm>.md, the optimised HLO (gzipped).
BUDGET=${BUDGET:-560} W=${W:-.whlrl} source experiments/device/common.sh
for N in ${NORMS:-float32 compute}; do
  timeout $(left 280) $S2E bench pretrain out_dir=/tmp/runs models=paper batch_sizes=${B:-64} dtypes=bfloat16 steps=10 norm_dtype=$N accum_steps=${ACCUM:-1} profile_dir=/tmp/profpt_$N ${EXTRA:-} 2>&1 | grep -e '^{' -e 'bench pretrain:' | tee -a $L
  t "bench_profile norm_dtype=$N"
  python3 -m experiments.profile_summary /tmp/profpt_$N top=40 out=$OUT/profile_$N.md out_dir=/tmp/runs | head -30
  gzip -c $(find /tmp/profpt_$N -name step.hlo.txt | head -1) > $OUT/step_$N.hlo.txt.gz
done
t summary
