#!/bin/bash
# Issue 19.2 / 19.3 on one GPU (fortieth session, 2026-12-22): the lever the feature probe points
# to, at GPU speed. bc_wide's recipe (its collect command and seed, its BC config, cls_weight 10,
# 4,500 steps) twice on the same GPU-collected data: the CNN alone (the control, `ctl`) and
# with the frozen ImageNet EfficientNet-Lite0 map beside it (`model.encoder=cnn+efficientnet_lite0
# model.effnet_features=s8`, `eff`). Then RAM-PPO (call_full.sh's arguments) from `eff`.
# The tree plus .whlmin plus the 18.8 MB ImageNet .pth pass the 64 MiB carry limit, so the
# stages split over calls on a warm machine (/tmp persists between chained calls):
#   STAGE=collect (carry .whlmin): install the wheels into /tmp/site, collect, train and export
#                 `ctl` (its parts come back: ctl.part-*).
#   STAGE=eff     (carry .effw: mkdir -p .effw && cp <packaged .pth> .effw/): train and export
#                 `eff` (eff.part-*), then start RAM-PPO from it for what the call has left.
#   STAGE=rl      (carry nothing): resume that RL run for RL_MIN minutes, export it (rl.part-*).
# (.effw and nothing hold no wheels: common.sh skips the install, the first call's /tmp/site serves.)
# PRE_MIN time-boxes each BC (the cosine schedule is sized by STEPS); every stage's metrics
# come back. `cat X.part-* > X.msgpack` reassembles a policy.
W=${W:-.whlmin} BUDGET=${BUDGET:-570} source experiments/device/common.sh
D=/tmp/data/train_wide; B=results/cpu-2026-12-17/encoder/config_cnn.json
PRE="--config $B data.sources=$D data.workers=8 eval_batches=4 out_dir=/tmp/bc steps=${STEPS:-4500} keep=1 checkpoint_every=500 cls_weight=10.0 max_minutes=${PRE_MIN:-4.0}"
RL="out_dir=/tmp/rl name=eff mode=ram envs=2048 iterations=100000 checkpoint_every=10 keep=1 ppo.minibatches=4 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=mixed env.scene.train_styles=wide"
bring() {  # bring RUN NAME: export the run, its parts and metrics under $OUT
  $S2E export $1 out=/tmp/$2.msgpack 2>&1 | tail -1 | tee -a $L
  split -b 15M /tmp/$2.msgpack $OUT/$2.part-; cp $1/metrics.jsonl $OUT/$2_metrics.jsonl; }
case ${STAGE:-collect} in
collect)
  [ -f $D/MANIFEST.json ] || timeout $(left 240) $S2E collect tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=2 styles=wide out=$D 2>&1 | grep -v -i warp | grep -v "it/s" | tail -3 | tee -a $L; t collect
  cp $D/MANIFEST.json $OUT/data_manifest.json
  timeout $(left 400) $S2E pretrain $PRE name=ctl 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t pretrain_ctl
  bring $(ls -d /tmp/bc/ctl-* | tail -1) ctl; t export_ctl ;;
eff)
  EFF=$(ls .effw/*.pth | head -1)
  timeout $(left 400) $S2E pretrain $PRE name=eff model.encoder=cnn+efficientnet_lite0 model.effnet_features=s8 model.encoder_weights=$EFF 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t pretrain_eff
  bring $(ls -d /tmp/bc/eff-* | tail -1) eff; t export_eff
  R=$(left 570); [ $R -gt 120 ] && timeout $R $S2E finetune policy=/tmp/eff.msgpack $RL max_minutes=$(awk "BEGIN{print ($R-20)/60}") 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t rl_start ;;
rl)
  R=$(ls -d /tmp/rl/eff-* | head -1)
  timeout $(left 570) $S2E finetune policy=/tmp/eff.msgpack $RL resume=$R max_minutes=${RL_MIN:-8.5} 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t rl_resume
  bring $R rl; t export_rl ;;
esac
ls -la $OUT
