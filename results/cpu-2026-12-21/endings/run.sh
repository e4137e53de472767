# How the episodes of the two GPU RL runs end held-out (2026-12-21, CPU, from the kept episodes):
# RAM-PPO from cls10 in the narrow styles (collapsed held-out) and from the wide-style BC in
# the wide styles (340 iterations, the held-out gain), each against its BC.
set -x
python -m experiments.paired_success results/gpu-2026-12-19/rl-cls10/episodes_heldout_full.jsonl a=bc b=full out=results/cpu-2026-12-21/endings/rl_cls10_narrow_heldout.md
python -m experiments.paired_success results/gpu-2026-12-20/rl-widebc-long/episodes_heldout_full.jsonl a=bc b=widebc out=results/cpu-2026-12-21/endings/rl_widebc_340_heldout.md
