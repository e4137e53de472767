# BC on wide-style expert data: the same collect command, episodes and seed as ../bc-cls-weight
# (cls10's data) but styles=wide (any paving, facade, asphalt and vegetation colours outside
# the held-out palettes, wider tiles, a light gain), then the same BC config, cls_weight=10,
# steps and seed as bc_cls10. One factor against cls10: the visual styles of the data. Then
# NavBench-MJX quick suite held-out and in the (narrow) train styles, each paired against
# bc_cls10's episodes of the same episodes; the mixture's peakedness held-out.
set -x
export JAX_PLATFORMS=cpu
B=results/cpu-2026-12-17/encoder/config_cnn.json
C=results/cpu-2026-12-19/bc-cls-weight
D=results/cpu-2026-12-19/bc-wide-cls10
W=${W:-/tmp/s28}
s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=2 styles=wide out=$W/train_wide
s2e pretrain --config $B data.sources=$W/train_wide eval_batches=4 out_dir=$W/bc name=bc-wide steps=4500 keep=3 max_minutes=60 cls_weight=10.0
R=$(ls -d $W/bc/bc-wide-* | tail -1)
s2e export $R out=$D/bc_wide.msgpack
cp $R/metrics.jsonl $D/metrics_bc_wide.jsonl
s2e eval --preset quick image_size=64 references= policy=wide=$D/bc_wide.msgpack out_dir=$W/ev name=heldout
cp $(ls -d $W/ev/heldout-* | tail -1)/episodes.jsonl $D/episodes_heldout_quick.jsonl
python -m experiments.paired_success $C/episodes_heldout_full.jsonl $D/episodes_heldout_quick.jsonl a=cls10 b=wide out=$D/paired_heldout_quick.md
s2e eval --preset quick image_size=64 references= bench.split=train policy=wide=$D/bc_wide.msgpack out_dir=$W/ev name=train
cp $(ls -d $W/ev/train-* | tail -1)/episodes.jsonl $D/episodes_train_quick.jsonl
python -m experiments.paired_success $C/episodes_train_quick.jsonl $D/episodes_train_quick.jsonl a=cls10 b=wide out=$D/paired_train_quick.md
