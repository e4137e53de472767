set -x
cd /work/main; export JAX_PLATFORMS=cpu
rm -rf /tmp/mixed/runs/bc-cnn64-mixed-s4500-*
time .venv/bin/s2e pretrain --config /tmp/eff/runs/bc-cnn64-20261217-035353/config.json anchors=/tmp/mixed/anchors-8.npz "data.sources=[/tmp/eff/data,/tmp/mixed/quad,/tmp/mixed/human]" out_dir=/tmp/mixed/runs name=bc-cnn64-mixed-s4500 steps=4500 max_minutes=40
R=$(ls -d /tmp/mixed/runs/bc-cnn64-mixed-s4500-*); .venv/bin/s2e export $R out=/tmp/mixed/bc_mixed_s4500.msgpack
echo TRAINDONE
time .venv/bin/python -m experiments.cross_embodiment --preset quick image_size=64 references= "policy=mixed4500=/tmp/mixed/bc_mixed_s4500.msgpack" out_dir=/tmp/mixed/ev3
echo ALLDONE
