# Issue 19.4, the main table's S2E-SFT row (the paper, section "RL vs SFT": "data collected via
# a pretrained policy interacting within the environment, episodes involving collisions
# removed"): the wide-style BC (bc_wide) drives in the wide train styles on new layouts
# (seed 3; its own data was seed 2), `s2e collect policy=` keeping only the episodes without
# a collision or leaving the walk, then the BC is trained further on them (`init=`, its config
# and anchors) for 1,500 steps at the learning rate of experiments/bc_vs_full.py's SFT
# (5e-5; bc_wide's own 1e-3 would restart its training). NavBench-MJX full suite held-out
# (416 episodes, CPU), paired against bc_wide's episodes.
set -x
export JAX_PLATFORMS=cpu
B=results/cpu-2026-12-17/encoder/config_cnn.json
V=results/cpu-2026-12-19/bc-wide-cls10
D=results/cpu-2026-12-22/sft
W=${W:-/tmp/s37}
[ -f $W/sft_data/MANIFEST.json ] || s2e collect policy=$V/bc_wide.msgpack tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=3 styles=wide out=$W/sft_data
s2e pretrain --config $B init=$V/bc_wide.msgpack data.sources=$W/sft_data eval_batches=4 out_dir=$W/bc name=sft steps=1500 warmup=100 lr=5e-5 keep=1 max_minutes=60 cls_weight=10.0
R=$(ls -d $W/bc/sft-* | tail -1)
s2e export $R out=$W/sft.msgpack
gzip -n -c $R/metrics.jsonl > $D/metrics_sft.jsonl.gz
cp $W/sft_data/MANIFEST.json $D/sft_data_MANIFEST.json
s2e eval references= plots_per_task=0 policy=sft=$W/sft.msgpack out_dir=$W/ev name=sft
E=$(ls -d $W/ev/sft-* | tail -1)
cp $E/results.md $D/results_heldout.md
gzip -n -c $E/episodes.jsonl > $D/episodes_heldout_full_sft.jsonl.gz
python -m experiments.paired_success $V/episodes_heldout_full.jsonl.gz $D/episodes_heldout_full_sft.jsonl.gz a=wide b=sft out=$D/paired_heldout_full_sft.md
