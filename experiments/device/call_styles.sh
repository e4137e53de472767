#!/bin/bash
# Issue 19, 2026-12-16: does a wider train distribution of visual styles carry BC to the
# held-out styles? Both BCs use the shape-space anchors (fixed this day). STAGE=1: expert data
# in the narrow train styles (/tmp/data/narrow-*) and in the wide ones
# (collect styles=wide, /tmp/data/wide-*), then the `small` BC on the narrow data; STAGE=2 on
# the warm machine: the `small` BC on the wide data, then NavBench-MJX (most likely
# trajectory) of both in the held-out styles and in the train styles, with the paired test.
# Policies come back in 15 MB parts. EPT: episodes per task; STEPS / PRE_MIN as call_bc.sh.
BUDGET=${BUDGET:-575} W=.whl source experiments/device/common.sh
collect() {  # collect NAME STYLES
  for half in "empty,both" "obstacle,pedestrian"; do
    timeout $(left 120) $S2E collect out=/tmp/data/$1-${half%%,*} tasks=$half styles=$2 episodes_per_task=${EPT:-192} worlds=192 steps=200 overwrite=true 2>&1 | grep -v -i warp | grep -v "it/s" | tail -2 | tee -a $L; t collect_$1_${half%%,*}
  done; }
pretrain() {  # pretrain NAME
  SRC=$(ls -d /tmp/data/$1-*/MANIFEST.json | xargs -n1 dirname | paste -sd,); echo "sources $1: $SRC" | tee -a $L
  PT=$(awk "BEGIN{print int(${PRE_MIN:-2.6}*60+80)}")
  timeout $(left $PT) $S2E pretrain --preset small name=bc-$1 out_dir=/tmp/runs data.sources=$SRC steps=${STEPS:-3000} max_minutes=${PRE_MIN:-2.6} warmup=200 log_every=100 checkpoint_every=1000 eval_every=1000 eval_batches=4 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t pretrain_$1
  P=$(ls -d /tmp/runs/bc-$1-* | tail -1); cp $P/metrics.jsonl $OUT/pretrain_$1_metrics.jsonl
  $S2E export $P out=/tmp/bc_$1.msgpack 2>&1 | tail -1 | tee -a $L
  split -b 15M /tmp/bc_$1.msgpack $OUT/bc_$1.part-; }
if [ "${STAGE:-1}" = 1 ]; then
  collect narrow narrow; collect wide wide; pretrain narrow
else
  [ -f /tmp/bc_narrow.msgpack ] || cat .devpol/bc_narrow.part-* > /tmp/bc_narrow.msgpack
  pretrain wide
  for S in heldout train; do
    timeout $(left 170) $S2E eval out_dir=/tmp/rl name=styles-$S bench.split=$S --policy bc_narrow=/tmp/bc_narrow.msgpack --policy bc_wide=/tmp/bc_wide.msgpack references= plots_per_task=0 2>&1 | grep -v -i warp | grep -v "it/s" | tail -8 | tee -a $L; t eval_$S
    E=$(ls -d /tmp/rl/styles-$S-* | tail -1); cp $E/results.md $OUT/navbench_styles_$S.md
    python3 -m experiments.paired_success $E/episodes.jsonl a=bc_narrow b=bc_wide out_dir=/tmp/rl out=$OUT/paired_styles_$S.md 2>&1 | tail -8 | tee -a $L
  done
fi
ls -la $OUT
