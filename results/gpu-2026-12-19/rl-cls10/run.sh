# RAM-PPO at GPU size from bc_cls10 (the best held-out BC, ../../cpu-2026-12-19/bc-cls-weight),
# one H200, 2026-12-19: two chained device calls (8 + 5 minutes of finetune, resumed exactly at
# iteration 243), then NavBench-MJX full suite (416 episodes) of BC and the RL policy held-out,
# with drawn actions held-out, and in the train styles; paired tests on this machine.
set -x
mkdir -p .devpol && cp results/cpu-2026-12-19/bc-cls-weight/bc_cls10.msgpack .devpol/bc_small.msgpack
# device call 1 (carry .whlrl)
W=.whlrl METHOD=full STAGE=train RL_MIN=8.0 EXPORT=1 BUDGET=580 bash experiments/device/call_full.sh
# device call 2: 5 more minutes, then the held-out eval (episodes.jsonl -> episodes_heldout_full.jsonl)
W=.whlrl METHOD=full STAGE=resume RL_MIN=5.0 EVAL=1 EXPORT=1 BUDGET=580 bash experiments/device/call_full.sh
# device call 3: the same policies with drawn actions, and in the train styles
#   s2e eval out_dir=/tmp/rl name=x sample=true --policy bc=$POL --policy full=$R references= plots_per_task=0
#   s2e eval out_dir=/tmp/rl name=x bench.split=train --policy bc=$POL --policy full=$R references= plots_per_task=0
D=results/gpu-2026-12-19/rl-cls10
for s in heldout_full train_full heldout_sampled; do
  python -m experiments.paired_success $D/episodes_$s.jsonl a=bc b=full out=$D/paired_$s.md
done
# CPU diagnostics: what the RAM branches add, in the train and in the held-out styles; how
# peaked the mixtures are and how far each policy's most likely trajectory reaches
BC=results/cpu-2026-12-19/bc-cls-weight/bc_cls10.msgpack
for s in heldout train; do
  python -m experiments.ram_gate_stats $D/rl_full.msgpack bc=$BC split=$s envs=16 out=$D/ram_gate_$s.md
  python -m experiments.mixture_stats policy=bc=$BC,full=$D/rl_full.msgpack split=$s scenes=13 out=$D/mixture_$s.md
done
