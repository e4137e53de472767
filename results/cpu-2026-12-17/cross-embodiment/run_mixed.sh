set -x
cd /work/main; export JAX_PLATFORMS=cpu
while ! grep -q COLLECTDONE /tmp/mixed/run.log; do sleep 10; done
time .venv/bin/s2e anchors "sources=[/tmp/eff/data,/tmp/mixed/quad,/tmp/mixed/human]" num_anchors=8 horizon=10 out=/tmp/mixed/anchors-8.npz
time .venv/bin/s2e pretrain --config /tmp/eff/runs/bc-cnn64-20261217-035353/config.json anchors=/tmp/mixed/anchors-8.npz "data.sources=[/tmp/eff/data,/tmp/mixed/quad,/tmp/mixed/human]" out_dir=/tmp/mixed/runs name=bc-cnn64-mixed
R=$(ls -d /tmp/mixed/runs/bc-cnn64-mixed-*); .venv/bin/s2e export $R out=/tmp/mixed/bc_mixed.msgpack
echo TRAINDONE
time .venv/bin/python -m experiments.cross_embodiment --preset quick image_size=64 "policy=bc=/tmp/xemb/bc_wheeled.msgpack,mixed=/tmp/mixed/bc_mixed.msgpack" out_dir=/tmp/mixed/ev
echo ALLDONE
