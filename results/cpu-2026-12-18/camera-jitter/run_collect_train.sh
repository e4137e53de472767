set -x
cd /work/main
export JAX_PLATFORMS=cpu
time .venv/bin/s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=40 worlds=40 steps=200 camera.mount_height_jitter=0.3 camera.mount_pitch_jitter_deg=8 out=/tmp/sw18/train_jit
B=results/cpu-2026-12-17/encoder/config_cnn.json
time .venv/bin/s2e pretrain --config $B data.sources=/tmp/sw18/train_jit eval_sources=/tmp/sw18/heldout eval_batches=16 out_dir=/tmp/sw18/bc name=bc-jit max_minutes=40
echo JITDONE
