# RAM-PPO on the 2-core CPU for 40 minutes from the BC that carries to the held-out styles
# (base seed 1), then the quick suite (wheeled, most likely trajectory) held-out and in the
# train styles, BC and Full on the same episodes, and the paired tables
set -x
export JAX_PLATFORMS=cpu
P=results/cpu-2026-12-18/camera-jitter-seed1/bc_base_seed1.msgpack
s2e finetune policy=$P mode=ram envs=32 iterations=100000 ppo.minibatches=2 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=mixed checkpoint_every=10 keep=2 out_dir=/tmp/sw20/rl name=full-cpu max_minutes=40
R=$(ls -d /tmp/sw20/rl/full-cpu-* | tail -1); s2e export $R out=/tmp/sw20/rl_full_cpu.msgpack
s2e eval --preset quick image_size=64 references= plots_per_task=0 policy=bc=$P,full=/tmp/sw20/rl_full_cpu.msgpack out_dir=/tmp/sw20/evrl name=heldout
s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train policy=bc=$P,full=/tmp/sw20/rl_full_cpu.msgpack out_dir=/tmp/sw20/evrl name=train
for N in heldout train; do E=$(ls -d /tmp/sw20/evrl/$N-* | tail -1); python -m experiments.paired_success $E/episodes.jsonl a=bc b=full > paired_$N.md; done
python -m experiments.ram_gate_stats /tmp/sw20/rl_full_cpu.msgpack bc=$P out_dir=/tmp/sw20/gate   # -> ram_gate_stats.md
