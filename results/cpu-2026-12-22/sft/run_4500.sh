# S2E-SFT at three times the training cost (issue 19.4; the paper's figure "SFT vs RL under
# increasing training cost"): the same SFT data as run.sh (bc_wide's own collision-free
# rollouts, seed 3, wide styles), the same config and learning rate, 4,500 steps instead of
# 1,500. NavBench-MJX full suite held-out, paired against bc_wide and against the 1,500-step SFT.
set -x
export JAX_PLATFORMS=cpu
B=results/cpu-2026-12-17/encoder/config_cnn.json
V=results/cpu-2026-12-19/bc-wide-cls10
D=results/cpu-2026-12-22/sft
W=${W:-/tmp/s38}
[ -f $W/sft_data/MANIFEST.json ] || s2e collect policy=$V/bc_wide.msgpack tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=3 styles=wide out=$W/sft_data
s2e pretrain --config $B init=$V/bc_wide.msgpack data.sources=$W/sft_data eval_batches=4 out_dir=$W/bc name=sft4500 steps=4500 warmup=100 lr=5e-5 keep=1 max_minutes=75 cls_weight=10.0
R=$(ls -d $W/bc/sft4500-* | tail -1)
s2e export $R out=$W/sft4500.msgpack
gzip -n -c $R/metrics.jsonl > $D/metrics_sft4500.jsonl.gz
s2e eval references= plots_per_task=0 policy=sft4500=$W/sft4500.msgpack out_dir=$W/ev name=sft4500
E=$(ls -d $W/ev/sft4500-* | tail -1)
cp $E/results.md $D/results_heldout_4500.md
gzip -n -c $E/episodes.jsonl > $D/episodes_heldout_full_sft4500.jsonl.gz
python -m experiments.paired_success $V/episodes_heldout_full.jsonl.gz $D/episodes_heldout_full_sft4500.jsonl.gz a=wide b=sft4500 out=$D/paired_heldout_full_sft4500.md
python -m experiments.paired_success $D/episodes_heldout_full_sft.jsonl.gz $D/episodes_heldout_full_sft4500.jsonl.gz a=sft b=sft4500 out=$D/paired_heldout_full_sft1500_vs_4500.md
