# RAM-PPO from cls10 (narrow-style data, mode cross-entropy 10x) in the wide train styles at GPU
# size: one H200 (warm machine, 2026-12-21, thirty-fifth session), 2,048 worlds, two calls
# (171 + 193 iterations), each followed by the full held-out suite of bc (cls10) and the run.
# The cell that separates the BC's data styles from the RL styles: RL from bc_wide in the wide
# styles never learned the obstacles; RL from cls10 in the narrow styles did (0.03 -> 0.27).
BC=results/cpu-2026-12-19/bc-cls-weight/bc_cls10.msgpack W=.whlrl METHOD=full STAGE=train RL_MIN=5.8 EVAL=1 EXPORT=1 \
  EXTRA="env.scene.train_styles=wide" NAME=wide BUDGET=560 bash experiments/device/call_full.sh   # -> episodes_it171
BC=results/cpu-2026-12-19/bc-cls-weight/bc_cls10.msgpack W=.whlrl METHOD=full STAGE=resume RL_MIN=5.4 EVAL=1 EXPORT=1 \
  EXTRA="env.scene.train_styles=wide" NAME=wide BUDGET=590 bash experiments/device/call_full.sh   # -> episodes_it364, metrics, rl_wide.msgpack
# third call on the same machine: the narrow train styles (cls10's own; bench.train_styles is
# narrow by default) and bc held-out once more alone (GPU eval repeatability):
#   s2e eval out_dir=/tmp/rl name=trainstyles bench.split=train --policy bc=$POL --policy wide=<run> references= plots_per_task=0
#   s2e eval out_dir=/tmp/rl name=repeat --policy bc=$POL references= plots_per_task=0
# Paired tables (this folder): python -m experiments.paired_success $R/episodes_<x>.jsonl.gz a=bc b=wide out=$R/paired_<x>.md
# Training curve: python -m experiments.training_curve $R/metrics.jsonl.gz window=40
# On the CPU afterwards (2-core, thirty-fifth session): the quick suite in the wide train styles
# (where the run trained), the exported policy against cls10:
#   s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train bench.train_styles=wide \
#     policy=cls10=$BC policy=wide=$R/rl_wide.msgpack out_dir=/tmp/ewide name=trainwide
#   -> episodes_trainwide_quick_cpu.jsonl.gz, paired_trainwide_quick_cpu.md
