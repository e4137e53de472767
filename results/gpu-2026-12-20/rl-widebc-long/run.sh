# RAM-PPO from the wide-style BC (../../cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack) in the
# wide train styles, measured at two lengths: the same recipe as ../rl-widebc (57 it.), one
# H200, 2026-12-20 (thirtieth session), two chained calls on a warm machine (carry .whlrl):
#   call 1: 8.5 min of finetune -> iteration 206 (exported: rl_widebc_206.msgpack)
#   call 2: resumed for 4 min -> iteration 340 (rl_widebc_340.msgpack), then NavBench-MJX full
#           suite held-out of BC and the 340-iteration policy (episodes_heldout_full.jsonl.gz)
#           and of the policy under BC's mode weights (episodes_heldout_basemodes.jsonl.gz)
set -x
BC=results/cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack W=.whlrl METHOD=full STAGE=train RL_MIN=8.5 EXPORT=1 EXTRA="env.scene.train_styles=wide" NAME=widebc BUDGET=585 bash experiments/device/call_full.sh
BC=results/cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack W=.whlrl METHOD=full STAGE=resume RL_MIN=4.0 EVAL=1 BASE_MODES=1 EXPORT=1 EXTRA="env.scene.train_styles=wide" NAME=widebc BUDGET=570 bash experiments/device/call_full.sh
D=results/gpu-2026-12-20/rl-widebc-long
python -m experiments.paired_success $D/episodes_heldout_full.jsonl.gz a=bc b=widebc out=$D/paired_heldout_full.md
zcat $D/episodes_heldout_basemodes.jsonl.gz | sed 's/"controller": "widebc"/"controller": "widebc_base"/' > /tmp/wbl.jsonl
python -m experiments.paired_success $D/episodes_heldout_full.jsonl.gz /tmp/wbl.jsonl a=bc b=widebc_base out=$D/paired_heldout_basemodes.md
# the 206-iteration policy on the CPU, held-out full suite, paired against the BC's CPU
# episodes of ../../cpu-2026-12-19/bc-wide-cls10 (same backend)
export JAX_PLATFORMS=cpu
V=results/cpu-2026-12-19/bc-wide-cls10
W=${W:-/tmp/s30}
s2e eval references= plots_per_task=0 policy=widebc206=$D/rl_widebc_206.msgpack out_dir=$W/ev name=heldout206
gzip -n -c $(ls -d $W/ev/heldout206-* | tail -1)/episodes.jsonl > $D/episodes_heldout_full_206_cpu.jsonl.gz
zcat $V/episodes_heldout_full.jsonl.gz | sed 's/"controller": "wide"/"controller": "bc"/' > /tmp/bcw.jsonl
python -m experiments.paired_success /tmp/bcw.jsonl $D/episodes_heldout_full_206_cpu.jsonl.gz a=bc b=widebc206 out=$D/paired_heldout_full_206_cpu.md
# the 340-iteration policy in the wide train styles (CPU, quick suite), paired against BC's
# episodes of ../../cpu-2026-12-20/rl-widebc-train (the same command)
T=results/cpu-2026-12-20/rl-widebc-train
s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train bench.train_styles=wide policy=widebc340=$D/rl_widebc_340.msgpack out_dir=$W/ev name=train340
gzip -n -c $(ls -d $W/ev/train340-* | tail -1)/episodes.jsonl > $D/episodes_train_quick_340_cpu.jsonl.gz
python -m experiments.paired_success $T/episodes_train_quick.jsonl.gz $D/episodes_train_quick_340_cpu.jsonl.gz a=bc b=widebc340 out=$D/paired_train_quick_340_cpu.md
