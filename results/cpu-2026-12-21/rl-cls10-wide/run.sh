# RAM-PPO from cls10 (narrow-style data, mode cross-entropy 10x) in the wide train styles,
# 35 CPU minutes (2-core CPU, 2026-12-21, thirty-fourth session): the cell that separates the
# BC's data styles from the RL styles (RESULTS.md 2026-12-21: cls10's camera pathway swerves
# for obstacles in the wide styles, bc_wide's barely does). Prediction: training obstacle
# success rises, unlike RL from bc_wide in the same styles (flat at 0.06-0.09).
# Then the quick suite held-out and in the wide train styles, paired against cls10.
set -x
export JAX_PLATFORMS=cpu
D=results/cpu-2026-12-21/rl-cls10-wide
P=results/cpu-2026-12-19/bc-cls-weight/bc_cls10.msgpack
W=${W:-/tmp/rlcw}
s2e finetune policy=$P mode=ram envs=32 iterations=100000 ppo.minibatches=2 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=mixed env.scene.train_styles=wide checkpoint_every=10 keep=2 out_dir=$W name=cls10wide max_minutes=${MIN:-35}
R=$(ls -d $W/cls10wide-* | tail -1)
gzip -n -c $R/metrics.jsonl > $D/metrics_cls10wide.jsonl.gz
s2e export $R out=$W/rl_cls10wide.msgpack
s2e eval --preset quick image_size=64 references= plots_per_task=0 policy=cls10=$P policy=rl=$W/rl_cls10wide.msgpack out_dir=$W/ev name=heldout
gzip -n -c $(ls -d $W/ev/heldout-* | tail -1)/episodes.jsonl > $D/episodes_heldout_quick.jsonl.gz
python -m experiments.paired_success $D/episodes_heldout_quick.jsonl.gz a=cls10 b=rl out=$D/paired_heldout_quick.md
s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train bench.train_styles=wide policy=cls10=$P policy=rl=$W/rl_cls10wide.msgpack out_dir=$W/ev name=trainwide
gzip -n -c $(ls -d $W/ev/trainwide-* | tail -1)/episodes.jsonl > $D/episodes_trainwide_quick.jsonl.gz
python -m experiments.paired_success $D/episodes_trainwide_quick.jsonl.gz a=cls10 b=rl out=$D/paired_trainwide_quick.md
