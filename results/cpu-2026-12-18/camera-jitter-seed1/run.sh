set -x
cd /work/main
export JAX_PLATFORMS=cpu
J="camera.mount_height_jitter=0.3 camera.mount_pitch_jitter_deg=8"
C="tasks=empty,obstacle,pedestrian,both episodes_per_task=40 worlds=40 steps=200 seed=1"
time .venv/bin/s2e collect $C out=/tmp/sw19/train_base
time .venv/bin/s2e collect $C $J out=/tmp/sw19/train_jit
B=results/cpu-2026-12-17/encoder/config_cnn.json
for A in base jit; do
time .venv/bin/s2e pretrain --config $B seed=1 data.seed=1 data.sources=/tmp/sw19/train_$A eval_sources=/tmp/sw18/heldout eval_batches=16 out_dir=/tmp/sw19/bc name=bc-$A max_minutes=40
R=$(ls -d /tmp/sw19/bc/bc-$A-* | tail -1); .venv/bin/s2e export $R out=/tmp/sw19/bc_$A.msgpack
done
echo BCDONE
time .venv/bin/python -m experiments.cross_embodiment --preset quick image_size=64 policy=base=/tmp/sw19/bc_base.msgpack,jit=/tmp/sw19/bc_jit.msgpack references= out_dir=/tmp/sw19/ev
time .venv/bin/s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train policy=base=/tmp/sw19/bc_base.msgpack,jit=/tmp/sw19/bc_jit.msgpack out_dir=/tmp/sw19/ev name=train
echo EVDONE
