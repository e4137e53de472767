set -x
cd /work/main
export JAX_PLATFORMS=cpu
time .venv/bin/s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=160 worlds=80 steps=200 seed=7 out=/tmp/data4/data
COMMON='--config results/cpu-2026-12-16/bc-cpu-reactive/config.json data.sources=/tmp/data4/data out_dir=/tmp/data4/runs model.image_size=64 model.context=2 data.batch_size=32 warmup=100 eval_every=500 checkpoint_every=500 max_minutes=40 model.cnn_widths=[16,32,64]'
time .venv/bin/s2e pretrain $COMMON name=bc-cnn64-d4-s1500 steps=1500
time .venv/bin/s2e pretrain $COMMON name=bc-cnn64-d4-s3000 steps=3000
echo TRAINDONE
