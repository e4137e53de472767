#!/bin/bash
# GPU eval repeatability (RESULTS.md 2026-12-21: three held-out evals of one policy on one H200
# differed in 57-69 of 416 episodes). REPEAT=N held-out evals (full suite) of the BC (BC=path,
# as in common.sh) with `deterministic=false` (XLA's default GPU kernels), then, with
# DETERMINISTIC=1, N more in fresh processes with `s2e eval`'s default since 2026-12-21
# (XLA_FLAGS=--xla_gpu_deterministic_ops=true; a separate compile: the flags are part of the
# compilation cache key). Each eval's wall clock goes to the log. Measured 2026-12-21 (H200):
# the deterministic evals repeat bit for bit at the same wall clock (RESULTS.md).
# REPEAT_DEFAULT=0 DETERMINISTIC=1 REPEAT=1 EVAL_EXTRA="--policy rl=FILE": one deterministic
# eval of the BC beside other policies (a paired test without the GPU's kernel noise).
# $OUT: episodes_default_<i>.jsonl, episodes_det_<i>.jsonl; pair them at home with
#   python -m experiments.paired_success episodes_default_1.jsonl episodes_default_2.jsonl a=bc@1 b=bc@2
BUDGET=${BUDGET:-400} source experiments/device/common.sh
bc_policy
one() {   # one held-out eval of the BC: $1 the label, $2 deterministic=true|false
  local name=$1
  timeout $(left 150) $S2E eval out_dir=/tmp/rep name=$name --policy bc=$POL references= \
    plots_per_task=0 $2 ${EVAL_EXTRA:-} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -3 | tee -a $L
  E=$(ls -d /tmp/rep/$name-* | tail -1); cp $E/episodes.jsonl $OUT/episodes_$name.jsonl; t $name
}
for i in $(seq ${REPEAT_DEFAULT:-${REPEAT:-3}}); do one default_$i deterministic=false; done
if [ -n "${DETERMINISTIC:-}" ]; then
  for i in $(seq ${REPEAT:-3}); do
    one det_$i deterministic=true; done
fi
ls -la $OUT
