#!/bin/bash
# Issue 20.2 (2026-12-24, forty-eighth session): the RAM-PPO update alone
# (experiments/bench_update.py: `small`, bf16, minibatch 4096, the finetune defaults) under
# XLA GPU flags, one process per flag set (the flags are part of the compile-cache key), the
# defaults first and again last to show the spread. The update runs at 9.6% MFU on an H200
# in small batched products (per head [91, 32] x [32, 16] over 32,768 batches) and
# memory-bound softmax / transpose fusions, so the kernels XLA picks for them are the lever:
#   W=.whlrl bash experiments/device/call_update_flags.sh    # carry [".whlrl"]; about 60 s a row
# SETS: ';'-separated flag sets ("" = the defaults). Rows under $OUT/log.txt tagged "flags=...";
# a flag this XLA does not know fails its row with the error's last lines.
BUDGET=${BUDGET:-560} W=${W:-.whlrl} source experiments/device/common.sh
SETS=${SETS:-;--xla_gpu_enable_triton_gemm=false;--xla_gpu_exhaustive_tiling_search=true;--xla_gpu_enable_command_buffer=;}
IFS=';' read -ra FS <<< "$SETS"
[ "${SETS: -1}" = ";" ] && FS+=("")          # a trailing ';': the defaults again
for F in "${FS[@]}"; do
  # XLA reads a value that does not start with "--" as a file name: no stray blank
  X=$(echo ${XLA_FLAGS:-} $F)
  XLA_FLAGS="$X" timeout $(left 120) python3 -m experiments.bench_update \
    out_dir=/tmp/runs variants=${VARIANT:-static_mask=true} > $OUT/row.txt 2>&1
  grep '^{' $OUT/row.txt | sed "s|^|flags=${F:-default} |" | tee -a $L
  grep -q '^{' $OUT/row.txt || { echo "flags=$F: no row; its last lines:"; tail -4 $OUT/row.txt; } \
    | tee -a $L
  t "flags=${F:-default}"
done
