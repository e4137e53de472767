# Issue 19.2, the lever the feature probe (../feature-probe) points to: bc_wide's exact data,
# config, cls_weight, steps and seed, with the frozen ImageNet EfficientNet-Lite0 map at
# stride 8 beside the trained CNN's (model.encoder=cnn+efficientnet_lite0: 64 + 40 channels
# at 8x8). Then NavBench-MJX full suite held-out (deterministic, CPU), paired with bc_wide,
# and the probe of its own features. Written 2026-12-22 (thirty-ninth session), NOT RUN YET:
# measured 2026-12-22: collect 8 min 15 s; training 1.07 steps/s (4,500 steps about 70 min,
# alone); then 15 min of eval on this 2-core CPU.
set -x
export JAX_PLATFORMS=cpu
B=results/cpu-2026-12-17/encoder/config_cnn.json
V=results/cpu-2026-12-19/bc-wide-cls10
D=results/cpu-2026-12-22/bc-effnet-beside
W=${W:-/tmp/s40}
EFF=$(python -c "from s2e_jax.models.efficientnet import packaged_weights as p; print(p())")
[ -f $W/train_wide/MANIFEST.json ] || s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=2 styles=wide out=$W/train_wide
s2e pretrain --config $B data.sources=$W/train_wide eval_batches=4 out_dir=$W/bc name=bc-effbeside steps=4500 keep=3 max_minutes=90 cls_weight=10.0 model.encoder=cnn+efficientnet_lite0 model.effnet_features=s8 model.encoder_weights=$EFF
R=$(ls -d $W/bc/bc-effbeside-* | tail -1)
s2e export $R out=$W/bc_effbeside.msgpack
gzip -n -c $R/metrics.jsonl > $D/metrics_bc_effbeside.jsonl.gz
s2e eval references= plots_per_task=0 policy=effbeside=$W/bc_effbeside.msgpack out_dir=$W/ev name=effbeside
E=$(ls -d $W/ev/effbeside-* | tail -1)
cp $E/results.md $D/results_heldout_effbeside.md
gzip -n -c $E/episodes.jsonl > $D/episodes_heldout_full_effbeside.jsonl.gz
python -m experiments.paired_success $V/episodes_heldout_full.jsonl.gz $D/episodes_heldout_full_effbeside.jsonl.gz a=wide b=effbeside out=$D/paired_heldout_full_effbeside.md
python -m experiments.feature_probe policy=$W/bc_effbeside.msgpack train_styles=wide out_dir=$W/probe out=$D/probe_effbeside.md
