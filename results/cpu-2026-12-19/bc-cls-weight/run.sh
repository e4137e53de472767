# BC with the mode cross-entropy weighted 10x (cls_weight=10), everything else as the best BC
# (../../cpu-2026-12-18/more-data-3x-4500: same data, recollected with its command and seed,
# same config, steps and seed), then NavBench-MJX full suite held-out (paired against the best
# BC's episodes of ../../cpu-2026-12-18/route-goals/episodes_final.jsonl, same command), the
# quick suite in the train styles for both, and the obstacle diagnosis
set -x
export JAX_PLATFORMS=cpu
B=results/cpu-2026-12-17/encoder/config_cnn.json
P0=results/cpu-2026-12-18/more-data-3x-4500/bc_base3x_4500.msgpack
D=results/cpu-2026-12-19/bc-cls-weight
W=${W:-/tmp/s26}
s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=2 out=$W/train_base3x
s2e pretrain --config $B data.sources=$W/train_base3x eval_batches=4 out_dir=$W/bc name=bc-cls10 steps=4500 keep=3 max_minutes=60 cls_weight=10.0
s2e export $(ls -d $W/bc/bc-cls10-* | tail -1) out=$D/bc_cls10.msgpack
s2e eval references=straight plots_per_task=1 policy=cls10=$D/bc_cls10.msgpack out_dir=$W/ev name=final
cp $(ls -d $W/ev/final-* | tail -1)/episodes.jsonl $D/episodes_heldout_full.jsonl
python -m experiments.paired_success results/cpu-2026-12-18/route-goals/episodes_final.jsonl $D/episodes_heldout_full.jsonl a=bc b=cls10 out=$D/paired_heldout_full.md
s2e eval --preset quick image_size=64 references= bench.split=train policy=bc=$P0,cls10=$D/bc_cls10.msgpack out_dir=$W/ev name=train
cp $(ls -d $W/ev/train-* | tail -1)/episodes.jsonl $D/episodes_train_quick.jsonl
python -m experiments.paired_success $D/episodes_train_quick.jsonl a=bc b=cls10 out=$D/paired_train_quick.md
for d in expert policy; do python -m experiments.obstacle_gap policy=$D/bc_cls10.msgpack drive=$d out=$D/gap_${d}_drives.md; done
python -m experiments.obstacle_gap policy=$D/bc_cls10.msgpack drive=expert goal=none out=$D/gap_expert_drives_goal_none.md
