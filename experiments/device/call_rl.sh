#!/bin/bash
# Device call 2 (2026-12-13, third session): RAM-PPO (Full) from the `small` BC policy of
# call 1, at two reward scales (0.01 and the paper's unscaled 1.0), time-boxed, then
# NavBench-MJX (full suite) of BC, both Full runs and the expert; training curves.
BUDGET=${BUDGET:-575} source experiments/device/common.sh
bc_policy
for RS in ${SCALES:-0.01 1.0}; do
  timeout $(left 250) $S2E finetune policy=$POL out_dir=/tmp/rl name=full-rs$RS mode=ram envs=${ENVS:-2048} iterations=100000 max_minutes=${RL_MIN:-3.1} checkpoint_every=1000 keep=1 ppo.minibatches=4 ppo.reward_scale=$RS 2>&1 | grep -v -i warp | grep -v "it/s" | tail -3 | tee -a $L; t full-rs$RS
done
ARGS="--policy bc=$POL"; for R in /tmp/rl/full-rs*; do ARGS="$ARGS --policy $(basename $R | sed 's/-20[0-9-]*$//')=$R"; done
timeout $(left 200) $S2E eval out_dir=/tmp/rl name=navbench $ARGS references=expert plots_per_task=1 2>&1 | grep -v -i warp | grep -v "it/s" | tail -30 | tee -a $L; t eval
python3 -c "
import pathlib, sys; from experiments.bc_vs_full import curves
runs = {p.name.rsplit('-', 2)[0]: p for p in sorted(pathlib.Path('/tmp/rl').glob('full-rs*'))}
curves('$OUT/curves.png', runs)" 2>&1 | tail -2
E=$(ls -d /tmp/rl/navbench-* | head -1); cp $E/results.md $E/results.json $E/sr.png $OUT/ 2>/dev/null
for R in /tmp/rl/full-rs*; do cp $R/metrics.jsonl $OUT/$(basename $R | sed "s/-20[0-9-]*$//")_metrics.jsonl; done
ls -la $OUT
