# BC on lapse (recovery) data: the same 120 episodes per task as ../bc-cls-weight (same collect
# command and seed), but the expert lapses (lapse=0.03: a lapse starts in about one step of 33,
# a random arc of its fan that stays clear for 1.2 s, for 3 steps) and each episode is cut before
# every lapse action, so no label shows a lapse. Same BC config, cls_weight=10, steps and seed as
# bc_cls10; then NavBench-MJX held-out and train styles, quick suite (route 0 of every scene;
# the CPU was half as fast as on the 18th, so the full suite did not fit), each paired against
# bc_cls10's episodes of the same episodes (the obstacle diagnosis was stopped for time). The BC run hit its
# 60-minute box and was resumed to 4,500 steps (an exact resume).
set -x
export JAX_PLATFORMS=cpu
B=results/cpu-2026-12-17/encoder/config_cnn.json
C=results/cpu-2026-12-19/bc-cls-weight
D=results/cpu-2026-12-19/bc-lapse
W=${W:-/tmp/s27}
s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=2 lapse=0.03 lapse_steps=3 out=$W/train_lapse
s2e pretrain --config $B data.sources=$W/train_lapse eval_batches=4 out_dir=$W/bc name=bc-lapse steps=4500 keep=3 max_minutes=60 cls_weight=10.0
R=$(ls -d $W/bc/bc-lapse-* | tail -1)
s2e pretrain resume=$R max_minutes=60
s2e export $R out=$D/bc_lapse.msgpack
s2e eval --preset quick image_size=64 references= policy=lapse=$D/bc_lapse.msgpack out_dir=$W/ev name=heldout
cp $(ls -d $W/ev/heldout-* | tail -1)/episodes.jsonl $D/episodes_heldout_quick.jsonl
python -m experiments.paired_success $C/episodes_heldout_full.jsonl $D/episodes_heldout_quick.jsonl a=cls10 b=lapse out=$D/paired_heldout_quick.md
s2e eval --preset quick image_size=64 references= bench.split=train policy=lapse=$D/bc_lapse.msgpack out_dir=$W/ev name=train
cp $(ls -d $W/ev/train-* | tail -1)/episodes.jsonl $D/episodes_train_quick.jsonl
python -m experiments.paired_success $C/episodes_train_quick.jsonl $D/episodes_train_quick.jsonl a=cls10 b=lapse out=$D/paired_train_quick.md
