#!/bin/bash
# Device call (2026-12-14): MFU of the `paper` AGDM step in bf16 against the batch size (64,
# the 2026-12-13 figure, then 128 and 256, the paper's batch), one row per stage.
# BATCHES picks the batch sizes (e.g. BATCHES="256" when device time is short).
BUDGET=${BUDGET:-580} source experiments/device/common.sh
for B in ${BATCHES:-64 128 256}; do
  timeout $(left 190) $S2E bench pretrain out_dir=/tmp/runs models=paper batch_sizes=$B dtypes=bfloat16 steps=10 2>&1 | grep '^{' | tee -a $L
  t "bench pretrain paper bs$B"
done
