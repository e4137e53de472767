# Does the camera pathway see obstacles in the styles RL trains in? (2026-12-21, CPU)
# RL from the wide-style BC in the wide styles never learned the obstacles (training obstacle
# success flat at 0.06-0.09 over 340 iterations), RL from cls10 in the narrow styles did
# (0.03 -> 0.27). Here both BCs act on the expert's states of the quick suite's 26
# obstacle-task episodes, the goal hidden (camera only) and given (both), in the narrow and the
# wide train styles, the wide ones with the luma floor of RL's obstacle_luma_min=0.1, and held-out.
set -x
export JAX_PLATFORMS=cpu
D=results/cpu-2026-12-21/obstacle-styles
WIDE=results/cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack
CLS=results/cpu-2026-12-19/bc-cls-weight/bc_cls10.msgpack
G="python -m experiments.obstacle_gap drive=expert out_dir=/tmp/og"
for goal in none both; do
  $G policy=$WIDE goal=$goal train_styles=narrow out=$D/wide_bc_narrow_goal_$goal.md
  $G policy=$WIDE goal=$goal train_styles=wide out=$D/wide_bc_wide_goal_$goal.md
  $G policy=$WIDE goal=$goal train_styles=wide luma_min=0.1 out=$D/wide_bc_wide_floor_goal_$goal.md
  $G policy=$CLS goal=$goal train_styles=wide out=$D/cls10_wide_goal_$goal.md
  $G policy=$WIDE goal=$goal split=heldout out=$D/wide_bc_heldout_goal_$goal.md
done
# 2026-12-21 (thirty-third session): cls10 held-out, the camera only
$G policy=$CLS goal=none split=heldout out=$D/cls10_heldout_goal_none.md
# the RL policy of 2026-12-19 (RAM-PPO from cls10 in the narrow styles, 419 iterations; train
# styles SR 0.48 -> 0.64, held-out 0.37 -> 0.13): its camera pathway in its styles and held-out
RL=results/gpu-2026-12-19/rl-cls10/rl_full.msgpack
$G policy=$RL goal=none train_styles=narrow out=$D/rl_cls10_narrow_goal_none.md
$G policy=$RL goal=none split=heldout out=$D/rl_cls10_heldout_goal_none.md
