# RAM-PPO in the wide train styles (env.scene.train_styles=wide: any colours outside the held-out
# palettes, wider tiles, a light gain) against RAM-PPO in the narrow ones the BC learnt
# from: the run of ../ram-ppo-cpu-100min (same BC, seed, worlds, settings) to its 70-minute
# policy's iteration count (753; ../ram-ppo-cpu-100min exported it at 70 min as
# rl_full_cpu_70min.msgpack), then the quick suite held-out (the benchmark), BC, narrow-70
# and wide on the same episodes, and the paired tables.
set -ex
export JAX_PLATFORMS=cpu
P=results/cpu-2026-12-18/more-data-3x-4500/bc_base3x_4500.msgpack
N70=${N70:-results/cpu-2026-12-18/ram-ppo-cpu-100min/rl_full_cpu_70min.msgpack}
W=${W:-/tmp/sw24w}
D=$(dirname "$0")
s2e finetune policy=$P mode=ram envs=32 iterations=753 ppo.minibatches=2 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=mixed env.scene.train_styles=wide checkpoint_every=10 keep=2 out_dir=$W/rl name=wide max_minutes=72
R=$(ls -d $W/rl/wide-* | tail -1); s2e export $R out=$W/rl_wide.msgpack
cp $R/metrics.jsonl $D/metrics_wide.jsonl; cp $R/config.json $D/config_wide.json
s2e eval --preset quick image_size=64 references= plots_per_task=0 policy=bc=$P,narrow70=$N70,wide=$W/rl_wide.msgpack out_dir=$W/ev name=heldout
E=$(ls -d $W/ev/heldout-* | tail -1); cp $E/episodes.jsonl $D/episodes_quick_heldout.jsonl; cp $E/results.md $D/navbench_quick_heldout.md
for B in narrow70 wide; do python -m experiments.paired_success $E/episodes.jsonl a=bc b=$B > $D/paired_heldout_bc_$B.md; done
python -m experiments.paired_success $E/episodes.jsonl a=narrow70 b=wide > $D/paired_heldout_narrow70_wide.md
