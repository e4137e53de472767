# Why BC presses into obstacles (2026-12-19, CPU): the best BC against the privileged expert on
# the same states of the quick suite's 26 obstacle-task episodes (train styles), then the
# gradient of each AGDM loss part on its training data (the data of ../../cpu-2026-12-18/
# more-data-3x, recollected with the same command and seed: 28,768 frames, identical count)
set -x
export JAX_PLATFORMS=cpu
P=results/cpu-2026-12-18/more-data-3x-4500/bc_base3x_4500.msgpack
D=results/cpu-2026-12-19/obstacle-diagnosis
python -m experiments.obstacle_gap policy=$P drive=expert out=$D/gap_expert_drives_goal_both.md
python -m experiments.obstacle_gap policy=$P drive=policy out=$D/gap_policy_drives_goal_both.md
python -m experiments.obstacle_gap policy=$P drive=expert goal=point out=$D/gap_expert_drives_goal_point.md
python -m experiments.obstacle_gap policy=$P drive=expert goal=none out=$D/gap_expert_drives_goal_none.md
s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=2 out=/tmp/s26/train_base3x
python $D/gradsplit.py $P /tmp/s26/train_base3x; python $D/gradsplit.py $P /tmp/s26/train_base3x -2
