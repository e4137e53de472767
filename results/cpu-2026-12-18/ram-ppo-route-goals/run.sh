# RAM-PPO on the 2-core CPU with route goals (env.route_goals=true: the policy sees the route's
# next waypoint), from the best BC (more-data-3x-4500), the recipe of ram-ppo-cpu-100min
# otherwise, for 45 minutes; then the quick suite with route goals (bench.goals=route),
# held-out and in the train styles, BC and the RL policy on the same episodes, paired
set -ex
export JAX_PLATFORMS=cpu
P=results/cpu-2026-12-18/more-data-3x-4500/bc_base3x_4500.msgpack
W=${W:-/tmp/sw25}
s2e finetune policy=$P mode=ram envs=32 iterations=100000 ppo.minibatches=2 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=mixed env.route_goals=true checkpoint_every=10 keep=2 out_dir=$W/rl name=route-cpu max_minutes=${MIN:-45}
R=$(ls -d $W/rl/route-cpu-* | tail -1); s2e export $R out=$W/rl_route_cpu.msgpack
D=$(dirname "$0")
cp $R/metrics.jsonl $D/metrics_route_cpu.jsonl; cp $W/rl_route_cpu.msgpack $D/
for S in heldout train; do
  s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.goals=route bench.split=$S policy=bc=$P,full=$W/rl_route_cpu.msgpack out_dir=$W/ev name=$S
  E=$(ls -d $W/ev/$S-* | tail -1); cp $E/episodes.jsonl $D/episodes_quick_$S.jsonl; cp $E/results.md $D/navbench_quick_$S.md
  python -m experiments.paired_success $E/episodes.jsonl a=bc b=full > $D/paired_$S.md
done
