# Issue 18 item 6 with the new Go2 walking policy (assets/locomotion/go2.msgpack, trained with
# the slow-end term on one H100, 2026-12-21, thirty-sixth session): the hierarchy's path
# tracking (the protocol of results/cpu-2026-12-17/path-tracking/: the first 10 m of 32
# held-out routes at 0.6 m/s) and the cross-embodiment table's walking-quadruped column again
# (quick suite, 26 held-out scenes x 4 tasks, the same episodes and policies as
# results/cpu-2026-12-21/cross-embodiment-humanoid/), then paired against the old Go2 policy's
# episodes (pair_old_new.py). 2-core CPU.
set -x
export JAX_PLATFORMS=cpu
D=results/cpu-2026-12-21/go2-fine
C=results/cpu-2026-12-17/cross-embodiment
W=${W:-/tmp/go2f}
python -m experiments.path_tracking robots=quadruped locomotion=legged out_dir=$W out=$D/tracking_quadruped_legged.md
python -m experiments.cross_embodiment --preset quick image_size=64 robots=quadruped locomotion=auto \
  policy=bc=$C/bc_wheeled.msgpack,mixed4500=$C/bc_mixed_s4500.msgpack,base3x4500=results/cpu-2026-12-18/more-data-3x-4500/bc_base3x_4500.msgpack \
  out_dir=$W name=quadruped-legged
E=$(ls -d $W/quadruped-legged-* | tail -1)
cp $E/cross_embodiment.md $D/
gzip -n -c $E/episodes.jsonl > $D/episodes_quadruped_legged.jsonl.gz
python $D/pair_old_new.py > $D/paired_old_new.md
