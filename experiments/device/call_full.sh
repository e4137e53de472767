#!/bin/bash
# Device calls of 2026-12-14: long RL runs from the `small` BC policy of 2026-12-13 (carried
# as .devpol/), each over several calls on a warm machine. METHOD=full (RAM-PPO), perpart
# (RAM-PPO with the per-part KL budget, the ablation of 2026-12-18), decft
# (DecFT-RL), scratch (S2E-PPO) or fullft (PPO on every weight from BC, the encoder
# included: 2026-12-22's feature probe found the frozen encoder's features poor at telling
# an obstacle ahead); TASK=mixed (default since the first run, which
# trained in `both` only) or one task. STAGE=train starts the run (checkpoints every 10
# iterations under /tmp/rl), STAGE=resume continues it for RL_MIN more minutes (RL_MIN counts
# the whole finetune command, setup and compile included); EVAL=1 then runs NavBench-MJX
# (full suite) of BC and every run under /tmp/rl (REFS=expert adds the expert), SAMPLE=1 a
# second time with actions drawn from the mixtures (`eval sample=true`, as RL trains;
# episodes_sampled.jsonl), TRAIN_STYLES=1 on the same episodes in the train styles
# (`bench.split=train`; episodes_train.jsonl), BASE_MODES=1 the RL policies held-out with the
# BC base's mode weights (`eval rl_modes=base`; episodes_basemodes.jsonl; POLICIES="label=file
# ..." adds carried RL exports to every eval), and
# EXPORT=1 brings the RL policies back in 15 MB parts (`cat rl_<run>.part-* > policy.msgpack`).
# NAME names the run (default METHOD), EXTRA adds finetune overrides (e.g. env.mode=eval or
# env.route_goals=true), EVAL_EXTRA eval overrides (e.g. bench.goals=route).
# $OUT takes 8 files: sr.png stays behind (`evaluate.sr_plot` redraws it from results.json);
# episodes*.jsonl come back for the paired test (`python -m experiments.paired_success`).
# RL in the wide train styles (RESULTS.md 2026-12-19): EXTRA="env.scene.train_styles=wide" NAME=wide.
BUDGET=${BUDGET:-575} source experiments/device/common.sh
bc_policy
M=${METHOD:-full}
case $M in
  full) MODE="mode=ram" ;; perpart) MODE="mode=ram ppo.kl_budget=per_part ppo.ratio=factored" ;;
  decft) MODE="mode=decft" ;; scratch) MODE="mode=full scratch=true" ;;
  fullft) MODE="mode=full" ;;   # every weight from BC, the encoder too (the probe's lever)
esac
ARGS="policy=$POL out_dir=/tmp/rl name=${NAME:-$M} $MODE envs=2048 iterations=100000 checkpoint_every=10 keep=1 ppo.minibatches=4 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=${TASK:-mixed} ${EXTRA:-}"
R=$(ls -d /tmp/rl/${NAME:-$M}-* 2>/dev/null | head -1)
if [ "${STAGE:-train}" = train ]; then
  timeout $(left 570) $S2E finetune $ARGS max_minutes=${RL_MIN:-8.2} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t $M
else
  timeout $(left 570) $S2E finetune $ARGS resume=$R max_minutes=${RL_MIN:-4.0} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t ${M}_resume
fi
# the training runs (not the eval folders): their metrics come back, they are the policies
RUNS=$(ls -d /tmp/rl/*-2* | grep -v -e navbench -e sampled -e trainstyles -e basemodes)
P=""; for X in ${POLICIES:-}; do P="$P --policy $X"; done
for R in $RUNS; do N=$(basename $R); cp $R/metrics.jsonl $OUT/${N%%-2*}_metrics.jsonl; P="$P --policy ${N%%-2*}=$R"; done
if [ -n "${EVAL:-}" ]; then
  timeout $(left 400) $S2E eval out_dir=/tmp/rl name=navbench --policy bc=$POL $P references=${REFS:-} plots_per_task=0 ${EVAL_EXTRA:-} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -14 | tee -a $L; t eval
  E=$(ls -d /tmp/rl/navbench-* | tail -1); cp $E/results.md $E/results.json $E/episodes.jsonl $OUT/ 2>/dev/null
fi
if [ -n "${SAMPLE:-}" ]; then
  timeout $(left 400) $S2E eval out_dir=/tmp/rl name=sampled sample=true --policy bc=$POL $P references= plots_per_task=0 ${EVAL_EXTRA:-} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -8 | tee -a $L; t eval_sampled
  E=$(ls -d /tmp/rl/sampled-* | tail -1); cp $E/episodes.jsonl $OUT/episodes_sampled.jsonl 2>/dev/null
fi
if [ -n "${TRAIN_STYLES:-}" ]; then   # the same episodes in the train styles (a diagnostic)
  timeout $(left 400) $S2E eval out_dir=/tmp/rl name=trainstyles bench.split=train --policy bc=$POL $P references= plots_per_task=0 ${EVAL_EXTRA:-} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -8 | tee -a $L; t eval_train_styles
  E=$(ls -d /tmp/rl/trainstyles-* | tail -1); cp $E/episodes.jsonl $OUT/episodes_train.jsonl 2>/dev/null
fi
if [ -n "${BASE_MODES:-}" ]; then   # RL's trajectories under BC's mode choice
  timeout $(left 400) $S2E eval out_dir=/tmp/rl name=basemodes rl_modes=base $P references= plots_per_task=0 ${EVAL_EXTRA:-} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -8 | tee -a $L; t eval_base_modes
  E=$(ls -d /tmp/rl/basemodes-* | tail -1); cp $E/episodes.jsonl $OUT/episodes_basemodes.jsonl 2>/dev/null
fi
if [ -n "${EXPORT:-}" ]; then
  for R in $RUNS; do N=$(basename $R)
    $S2E export $R out=/tmp/${N%%-2*}.msgpack 2>&1 | tail -1; split -b 15M /tmp/${N%%-2*}.msgpack $OUT/rl_${N%%-2*}.part-; done
fi
ls -la $OUT
