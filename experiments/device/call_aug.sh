#!/bin/bash
# Device call after call_bc.sh on the warm machine (its expert data in /tmp/data, its BC in
# /tmp/bc_small.msgpack): the same `small` BC pretraining with photometric augmentation
# (`color_jitter`, s2e_jax/augment.py; JITTER, default 0.5: the strength at which 82% of
# the held-out frames are as close in colour to jittered train frames as unseen train frames
# are, experiments/jitter_coverage.py, RESULTS.md), then NavBench-MJX of both BC
# policies in the held-out styles (the benchmark) and in the train styles (bench.split=train),
# most likely trajectory. Question: does colour variety in pretraining make the CNN's mode
# weights carry to the held-out palettes (RESULTS.md, 2026-12-14: peaked in train styles,
# flat in held-out)? PRE_MIN / STEPS as in call_bc.sh (use the same values for both);
# SCENES (default 26, the full suite) sets bench.scenes of both evals; STATS=1 adds
# mixture_stats of both policies in both splits; EXPORT=1 brings the new policy back in 15 MB
# parts (instead of STATS: $OUT takes 8 files).
BUDGET=${BUDGET:-575} source experiments/device/common.sh
bc_policy
SRC=$(ls -d /tmp/data/*/MANIFEST.json 2>/dev/null | xargs -n1 dirname | paste -sd,); echo "sources: $SRC" | tee -a $L
PT=$(awk "BEGIN{print int(${PRE_MIN:-2.6}*60+80)}")
timeout $(left $PT) $S2E pretrain --preset small name=pretrain-jitter out_dir=/tmp/runs data.sources=$SRC steps=${STEPS:-6000} max_minutes=${PRE_MIN:-2.6} color_jitter=${JITTER:-0.5} ${PRE_EXTRA:-} warmup=200 log_every=100 checkpoint_every=1000 eval_every=1000 eval_batches=4 2>&1 | grep -v -i warp | grep -v "it/s" | tail -6 | tee -a $L; t pretrain_jitter
P=$(ls -d /tmp/runs/pretrain-jitter-* | tail -1); cp $P/metrics.jsonl $OUT/pretrain_jitter_metrics.jsonl
$S2E export $P out=/tmp/bc_jitter.msgpack 2>&1 | tail -1 | tee -a $L; t export
for S in heldout train; do
  timeout $(left 200) $S2E eval out_dir=/tmp/rl name=aug-$S bench.split=$S bench.scenes=${SCENES:-26} --policy bc=$POL --policy bc_jitter=/tmp/bc_jitter.msgpack references= plots_per_task=0 2>&1 | grep -v -i warp | grep -v "it/s" | tail -8 | tee -a $L; t eval_$S
  E=$(ls -d /tmp/rl/aug-$S-* | tail -1); cp $E/results.md $OUT/navbench_aug_$S.md; cp $E/episodes.jsonl $OUT/episodes_aug_$S.jsonl 2>/dev/null
done
if [ -n "${STATS:-}" ]; then for S in heldout train; do
  timeout $(left 60) python3 -m experiments.mixture_stats policy=bc=$POL,bc_jitter=/tmp/bc_jitter.msgpack split=$S steps=0,20 out_dir=/tmp/rl out=$OUT/mixture_stats_$S.md 2>&1 | tail -6 | tee -a $L; t stats_$S; done; fi
[ -n "${EXPORT:-}" ] && split -b 15M /tmp/bc_jitter.msgpack $OUT/bc_jitter.part-
ls -la $OUT
