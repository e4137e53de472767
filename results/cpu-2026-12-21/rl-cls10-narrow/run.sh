# The control of rl-cls10-wide/: RAM-PPO from cls10 in its own (narrow) train styles, the same
# 35 CPU minutes and settings (2-core CPU, 2026-12-21, thirty-fourth session). On one H200 the
# same start learned the obstacles in these styles (training obstacle success 0.03 -> 0.27 over
# 419 iterations of 2,048 worlds, 2026-12-19); if 32 CPU worlds learn nothing here either, the
# flat obstacle success of the wide run says nothing about the styles, only about the size.
# Then the quick suite held-out and in its (narrow) train styles, paired against cls10 (on
# 2026-12-21 the train-styles eval was stopped to free the CPU for the test suite and rerun
# alone after it, the same command).
set -x
export JAX_PLATFORMS=cpu
D=results/cpu-2026-12-21/rl-cls10-narrow
P=results/cpu-2026-12-19/bc-cls-weight/bc_cls10.msgpack
W=${W:-/tmp/rlcn}
s2e finetune policy=$P mode=ram envs=32 iterations=100000 ppo.minibatches=2 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=mixed checkpoint_every=10 keep=2 out_dir=$W name=cls10narrow max_minutes=${MIN:-35}
R=$(ls -d $W/cls10narrow-* | tail -1)
gzip -n -c $R/metrics.jsonl > $D/metrics_cls10narrow.jsonl.gz
s2e export $R out=$W/rl_cls10narrow.msgpack
s2e eval --preset quick image_size=64 references= plots_per_task=0 policy=cls10=$P policy=rl=$W/rl_cls10narrow.msgpack out_dir=$W/ev name=heldout
gzip -n -c $(ls -d $W/ev/heldout-* | tail -1)/episodes.jsonl > $D/episodes_heldout_quick.jsonl.gz
python -m experiments.paired_success $D/episodes_heldout_quick.jsonl.gz a=cls10 b=rl out=$D/paired_heldout_quick.md
s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train policy=cls10=$P policy=rl=$W/rl_cls10narrow.msgpack out_dir=$W/ev name=trainnarrow
gzip -n -c $(ls -d $W/ev/trainnarrow-* | tail -1)/episodes.jsonl > $D/episodes_trainnarrow_quick.jsonl.gz
python -m experiments.paired_success $D/episodes_trainnarrow_quick.jsonl.gz a=cls10 b=rl out=$D/paired_trainnarrow_quick.md
