#!/bin/bash
# Issue 19.4: the anchor sweep at GPU size (the paper's appendix table: 1 / 4 / 8 / 16 / 64
# anchors, minADE / minFDE / mAP), written 2026-12-21 (thirty-sixth session), not run yet.
# Expert data as call_bc.sh collects it (four tasks, 256 episodes each on train streets,
# about 61k frames) plus 64 episodes per task on held-out streets for the evaluation (as the
# CPU sweep of results/cpu-2026-12-18/anchor-sweep-heldout/), kept under /tmp/data for a
# second call on the warm machine; then `s2e sweep anchors` over COUNTS with the `small`
# model, STEPS steps each (the cosine schedule ends at 0: every run anneals), each run
# time-boxed at RUN_MIN minutes. One call fits about three counts after collecting:
#   COUNTS=1,4,8 W=.whlmin bash experiments/device/call_sweep.sh     # collect + 3 runs
#   COUNTS=16,64 W=.whlmin bash experiments/device/call_sweep.sh     # warm: 2 more runs
# $OUT: anchors.md / .json, each run's metrics.jsonl (merge the two tables at home).
BUDGET=${BUDGET:-575} W=${W:-.whlmin} source experiments/device/common.sh
[ -f /tmp/data/a/MANIFEST.json ] || { timeout $(left 110) $S2E collect out=/tmp/data/a tasks=empty,both episodes_per_task=256 worlds=256 steps=200 overwrite=true 2>&1 | grep -v -i warp | grep -v "it/s" | tail -2 | tee -a $L; t collect_a; }
[ -f /tmp/data/b/MANIFEST.json ] || { timeout $(left 100) $S2E collect out=/tmp/data/b tasks=obstacle,pedestrian episodes_per_task=256 worlds=256 steps=200 overwrite=true 2>&1 | grep -v -i warp | grep -v "it/s" | tail -2 | tee -a $L; t collect_b; }
[ -f /tmp/data/heldout/MANIFEST.json ] || { timeout $(left 150) $S2E collect out=/tmp/data/heldout tasks=empty,obstacle,pedestrian,both episodes_per_task=64 worlds=256 steps=200 split=heldout seed=11 overwrite=true 2>&1 | grep -v -i warp | grep -v "it/s" | tail -2 | tee -a $L; t collect_heldout; }
RUN_S=$(awk "BEGIN{print int(${RUN_MIN:-2.2}*60)}")
N=$(echo ${COUNTS:-1,4,8} | tr ',' '\n' | wc -l)
timeout $(left $(( N * (RUN_S + 45) ))) $S2E sweep anchors out_dir=/tmp/sweep counts=${COUNTS:-1,4,8} \
  base.data.sources=/tmp/data/a,/tmp/data/b base.eval_sources=/tmp/data/heldout \
  base.steps=${STEPS:-1500} base.warmup=100 base.max_minutes=${RUN_MIN:-2.2} base.log_every=100 \
  base.eval_every=500 base.eval_batches=16 base.checkpoint_every=500 base.keep=1 ${EXTRA:-} 2>&1 \
  | grep -v -i warp | grep -v "it/s" | tail -12 | tee -a $L; t sweep
S=$(ls -dt /tmp/sweep/sweep-anchors-* | head -1)
cp $S/anchors.md $S/anchors.json $OUT/ 2>/dev/null
for R in $S/anchors-*; do B=$(basename $R); cp $R/metrics.jsonl $OUT/metrics_${B%%-2*}.jsonl; done
ls -la $OUT
