# 3x expert data (the 28,768-frame set of ../more-data-3x, data seed 2) at the same number of
# epochs as the 1x runs: 4,500 BC steps instead of 1,500 (about 33 CPU minutes), then the quick
# suite held-out on the three robots and the paired table against base seed 1 and base3x
set -x
export JAX_PLATFORMS=cpu
B=results/cpu-2026-12-17/encoder/config_cnn.json
s2e pretrain --config $B data.sources=/tmp/sw19/train_base3x eval_sources=/tmp/sw18/heldout eval_batches=16 out_dir=/tmp/sw20/bc name=bc-base3x-4500 steps=4500 keep=10 max_minutes=45
s2e export $(ls -d /tmp/sw20/bc/bc-base3x-4500-* | tail -1) out=/tmp/sw20/bc_base3x_4500.msgpack
python -m experiments.cross_embodiment --preset quick image_size=64 policy=base3x4500=/tmp/sw20/bc_base3x_4500.msgpack references= out_dir=/tmp/sw20/ev
E=$(ls -d /tmp/sw20/ev/cross-* | tail -1)
python results/cpu-2026-12-18/camera-jitter-seed1/pair_all.py paired_heldout_vs_base1_and_base3x.md base1 \
  base1=results/cpu-2026-12-18/camera-jitter-seed1/episodes_heldout_three_robots.jsonl:base \
  base3x4500=$E/episodes.jsonl:base3x4500 \
  base3x=results/cpu-2026-12-18/more-data-3x/episodes_heldout_three_robots.jsonl:base3x
