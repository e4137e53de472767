set -x
cd /work/main
export JAX_PLATFORMS=cpu
J="camera.mount_height_jitter=0.3 camera.mount_pitch_jitter_deg=8"
C="tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=2"
time .venv/bin/s2e collect $C out=/tmp/sw19/train_base3x
time .venv/bin/s2e collect $C $J out=/tmp/sw19/train_jit3x
B=results/cpu-2026-12-17/encoder/config_cnn.json
for A in base3x jit3x; do
time .venv/bin/s2e pretrain --config $B data.sources=/tmp/sw19/train_$A eval_sources=/tmp/sw18/heldout eval_batches=16 out_dir=/tmp/sw19/bc name=bc-$A max_minutes=40
R=$(ls -d /tmp/sw19/bc/bc-$A-* | tail -1); .venv/bin/s2e export $R out=/tmp/sw19/bc_$A.msgpack
done
echo BC3DONE
time .venv/bin/python -m experiments.cross_embodiment --preset quick image_size=64 policy=base3x=/tmp/sw19/bc_base3x.msgpack,jit3x=/tmp/sw19/bc_jit3x.msgpack references= out_dir=/tmp/sw19/ev3
echo EV3DONE
