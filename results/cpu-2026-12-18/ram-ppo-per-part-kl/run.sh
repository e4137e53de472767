# The per-part KL budget (ppo.kl_budget=per_part, ratio=factored; commit 6cf5428) against the
# paper's joint budget: the 100-minute CPU run of ../ram-ppo-cpu-100min (same BC, seed,
# worlds and settings), the mode surrogate with its own Adam moments and learning rate.
# Planned for 1,017 iterations; stopped by SIGTERM after 161 (20.5 min, a checkpoint at
# 161) once its training success had halved, then the quick suite in the train styles (where
# it trained), BC and per-part on the same episodes, and the paired table.
set -x
export JAX_PLATFORMS=cpu
P=results/cpu-2026-12-18/more-data-3x-4500/bc_base3x_4500.msgpack
W=${W:-/tmp/sw24}
D=$(dirname "$0")
s2e finetune policy=$P mode=ram envs=32 iterations=1017 ppo.minibatches=2 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=mixed checkpoint_every=10 keep=2 out_dir=$W/rl name=perpart ppo.kl_budget=per_part ppo.ratio=factored max_minutes=105
R=$(ls -d $W/rl/perpart-* | tail -1); s2e export $R out=$W/rl_perpart_161.msgpack
cp $R/metrics.jsonl $D/metrics_perpart_161.jsonl; cp $R/config.json $D/config_perpart.json
s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train policy=bc=$P,perpart=$W/rl_perpart_161.msgpack out_dir=$W/ev name=train161
E=$(ls -d $W/ev/train161-* | tail -1); cp $E/episodes.jsonl $D/episodes_quick_train_161.jsonl; cp $E/results.md $D/navbench_quick_train_161.md
python -m experiments.paired_success $E/episodes.jsonl a=bc b=perpart > $D/paired_train_bc_perpart_161.md
