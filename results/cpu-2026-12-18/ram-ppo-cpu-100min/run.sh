# RAM-PPO on the 2-core CPU for 100 minutes (2.5x the run of ram-ppo-cpu-from-carrying-bc)
# from the best BC (more-data-3x-4500, the GPU call's starting policy), then the quick suite
# (wheeled, most likely trajectory) held-out and in the train styles, BC and Full on the same
# episodes, the paired tables, and what the RAM branches add (ram_gate_stats)
set -x
export JAX_PLATFORMS=cpu
P=results/cpu-2026-12-18/more-data-3x-4500/bc_base3x_4500.msgpack
W=${W:-/tmp/sw23}
s2e finetune policy=$P mode=ram envs=32 iterations=100000 ppo.minibatches=2 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=mixed checkpoint_every=10 keep=2 out_dir=$W/rl name=full-cpu max_minutes=100
R=$(ls -d $W/rl/full-cpu-* | tail -1); s2e export $R out=$W/rl_full_cpu.msgpack
s2e eval --preset quick image_size=64 references= plots_per_task=0 policy=bc=$P,full=$W/rl_full_cpu.msgpack out_dir=$W/evrl name=heldout
s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train policy=bc=$P,full=$W/rl_full_cpu.msgpack out_dir=$W/evrl name=train
D=$(dirname "$0")
for N in heldout train; do E=$(ls -d $W/evrl/$N-* | tail -1); python -m experiments.paired_success $E/episodes.jsonl a=bc b=full > $D/paired_$N.md; done
python -m experiments.ram_gate_stats $W/rl_full_cpu.msgpack bc=$P out_dir=$W/gate   # stats.md -> ram_gate_stats_100min.md
# the 35- and 70-minute rows: while the run trained, `s2e export $R out=$W/rl_full_cpu_${M}min.msgpack`
# at M = 35 and 70 minutes after its start (steps 400 and 753), then the same ram_gate_stats on each
