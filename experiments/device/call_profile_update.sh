#!/bin/bash
# Issue 20.2, profile first (2026-12-24, forty-eighth session): the RAM-PPO update alone
# (experiments/bench_update.py: `small`, bf16, minibatch 4096, the finetune defaults: static
# mask, projected cross-attention) with a jax.profiler trace of one timed call per variant,
# summarised on the machine by experiments/profile_summary.py. The last whole-iteration
# profile (2026-12-23, H100) predates the static mask; the fold, built from it, lost on an
# H200. VARIANTS as call_bench_update.sh (default, since 2026-12-24's forty-ninth session: the
# defaults (XLA's attention kernel), Pallas' fused kernel, cuDNN's, Flax's).
#   W=.whlrl bash experiments/device/call_profile_update.sh     # carry [".whlrl"]; about 400 s
# $OUT: log.txt (rows), update.md, profile_<variant>.md, update_<variant>.hlo.txt.gz, and
# trace_<variant>.json.gz (the trace, if under 15 MB)
BUDGET=${BUDGET:-560} W=${W:-.whlrl} source experiments/device/common.sh
V=${VARIANTS:-attention=xla;attention=pallas;attention=cudnn;attention=flax}
timeout $(left 420) python3 -m experiments.bench_update out_dir=/tmp/runs "variants=$V" \
  profile_dir=/tmp/profu 2>&1 | grep '^{' | tee -a $L
cp /tmp/runs/bench-update-*/update.md $OUT/ 2>/dev/null
t bench_update
# the raw traces and HLO first (a call cut short still brings them back to summarise here)
for D in /tmp/profu/*/; do
  N=$(basename $D)
  gzip -c $D/update.hlo.txt > $OUT/update_$N.hlo.txt.gz
  F=$(find $D -name '*.trace.json.gz' | head -1)
  [ -n "$F" ] && [ $(stat -c %s $F) -lt 15000000 ] && cp $F $OUT/trace_$N.json.gz
done
for D in /tmp/profu/*/; do
  N=$(basename $D)
  timeout $(left 60) python3 -m experiments.profile_summary $D top=40 out=$OUT/profile_$N.md \
    out_dir=/tmp/runs | tail -60
done
t summary
