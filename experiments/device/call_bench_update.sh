#!/bin/bash
# Issue 20.2 (2026-12-24): the RAM-PPO update alone per variant (experiments/bench_update.py:
# `small`, minibatch 4096, bf16, the finetune defaults), then the whole iteration (`s2e bench
# ppo` at 4k worlds, as call_bench_memory_pad.sh) with the defaults and with a variant, one
# card, one call. Default since 2026-12-24 (fifty-second session): Flax's placement of the
# attention biases (finetune.attention_bias=keys) against the lean one (outputs: the key
# bias dropped, the value bias on the outputs; no pass over the projected memory). The
# fifty-first / fifty-second sessions' rows (ours against Pallas' library kernel: 1.22x
# update, 1.14x iteration on an H100): VARIANTS="attention=pallas;attention=pallas_block"
# ITER="static_mask=true,attention=pallas static_mask=true". The forty-ninth session's rows:
# VARIANTS="attention=xla;attention=pallas"
# ITER="static_mask=true,attention=xla static_mask=true,attention=pallas"; the fold rows of
# the forty-eighth session: VARIANTS="cross_attention=project;cross_attention=fold"
# ITER="static_mask=true static_mask=true,cross_attention=fold".
#   W=.whlrl bash experiments/device/call_bench_update.sh      # carry [".whlrl"]; about 450 s
# VARIANTS picks the update rows (';' between variants, ',' between a variant's overrides);
# PPO=0 skips the iteration rows (about 100 s for the update rows alone); UARGS adds
# bench_update overrides (UARGS="model=paper minibatch=512").
BUDGET=${BUDGET:-560} W=${W:-.whlrl} source experiments/device/common.sh
V=${VARIANTS:-attention_bias=keys;attention_bias=outputs}
timeout $(left 200) python3 -m experiments.bench_update out_dir=/tmp/runs "variants=$V" ${UARGS:-} 2>&1 \
  | grep '^{' | tee -a $L
for f in /tmp/runs/bench-update-*/update.md; do   # one table per bench_update run
  [ -f "$f" ] && cp "$f" "$OUT/$(basename "$(dirname "$f")").md"; done
t bench_update
[ "${PPO:-1}" = 0 ] && exit 0
# the iteration rows: call_bench_memory_pad.sh's `s2e bench ppo` (wheels already installed)
ROWS=${ITER:-static_mask=true static_mask=true,attention_bias=outputs} W=none BUDGET=$(left 400) \
  bash experiments/device/call_bench_memory_pad.sh
