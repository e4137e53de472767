# RAM-PPO from the wide-style BC (../../cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack) in the
# wide train styles, one H200, 2026-12-20: one device call (carry .whlrl only; BC= takes the
# tracked export): 4 minutes of finetune (57 iterations, 3.7M env steps, 96,131 layouts),
# then NavBench-MJX full suite held-out of BC and the RL policy (episodes_heldout_full.jsonl)
# and of the RL policy under BC's mode weights (`eval rl_modes=base`;
# episodes_heldout_basemodes.jsonl); paired tests here (same machine's episodes). The
# jsonl files are kept gzipped (`gzip -n`); paired_success reads either.
set -x
BC=results/cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack W=.whlrl METHOD=full STAGE=train RL_MIN=4.0 EVAL=1 BASE_MODES=1 EXPORT=1 EXTRA="env.scene.train_styles=wide" NAME=widebc BUDGET=540 bash experiments/device/call_full.sh
# (the call's $OUT: episodes.jsonl -> episodes_heldout_full.jsonl, episodes_basemodes.jsonl ->
#  episodes_heldout_basemodes.jsonl, widebc_metrics.jsonl -> metrics_widebc.jsonl,
#  cat rl_widebc.part-* > rl_widebc.msgpack, results.md -> results_heldout.md, log.txt)
D=results/gpu-2026-12-20/rl-widebc
python -m experiments.paired_success $D/episodes_heldout_full.jsonl a=bc b=widebc out=$D/paired_heldout_full.md
zcat $D/episodes_heldout_basemodes.jsonl.gz | sed 's/"controller": "widebc"/"controller": "widebc_base"/' > /tmp/wb.jsonl
python -m experiments.paired_success $D/episodes_heldout_full.jsonl /tmp/wb.jsonl a=bc b=widebc_base out=$D/paired_heldout_basemodes.md
python -m experiments.paired_success $D/episodes_heldout_full.jsonl /tmp/wb.jsonl a=widebc b=widebc_base out=$D/paired_heldout_own_vs_base_modes.md
# against cls10 (the narrow-style BC) on the same H200 episodes of ../../gpu-2026-12-19/rl-cls10
zcat results/gpu-2026-12-19/rl-cls10/episodes_heldout_full.jsonl.gz | sed 's/"controller": "bc"/"controller": "cls10"/' | grep cls10 > /tmp/cls10gpu.jsonl
python -m experiments.paired_success /tmp/cls10gpu.jsonl $D/episodes_heldout_full.jsonl a=cls10 b=widebc out=$D/paired_heldout_full_vs_cls10.md
