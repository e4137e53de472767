# Issue 18 item 6: the cross-embodiment table's humanoid row again, now that the G1-class humanoid
# walks on its simulated legs (assets/locomotion/g1.msgpack, 150.7M steps, 2026-12-21) instead
# of sliding its planar base. The same quick suite (26 held-out scenes x 4 tasks, the same
# episodes as the tables of 2026-12-17 / 2026-12-18), 2-core CPU (thirty-fifth session).
# BCs: bc_wheeled (wheeled data, 2026-12-17 table), bc_mixed_s4500 (mixed-robot data, the same
# epochs), base3x4500 (the best BC, wheeled data). Then paired against the same policies'
# episodes on the wheeled robot and on the humanoid's planar base.
set -x
export JAX_PLATFORMS=cpu
D=results/cpu-2026-12-21/cross-embodiment-humanoid
C=results/cpu-2026-12-17/cross-embodiment
W=${W:-/tmp/xeh}
python -m experiments.cross_embodiment --preset quick image_size=64 robots=humanoid locomotion=auto \
  policy=bc=$C/bc_wheeled.msgpack,mixed4500=$C/bc_mixed_s4500.msgpack,base3x4500=results/cpu-2026-12-18/more-data-3x-4500/bc_base3x_4500.msgpack \
  out_dir=$W name=humanoid-legged
E=$(ls -d $W/humanoid-legged-* | tail -1)
cp $E/cross_embodiment.md $D/
gzip -n -c $E/episodes.jsonl > $D/episodes_humanoid_legged.jsonl.gz
