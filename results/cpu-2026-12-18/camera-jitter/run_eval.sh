set -x
cd /work/main
export JAX_PLATFORMS=cpu
time .venv/bin/python -m experiments.cross_embodiment --preset quick image_size=64 policy=base=/tmp/sw18/bc_base.msgpack,jit=/tmp/sw18/bc_jit.msgpack references= out_dir=/tmp/sw18/ev
time .venv/bin/s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train policy=base=/tmp/sw18/bc_base.msgpack,jit=/tmp/sw18/bc_jit.msgpack out_dir=/tmp/sw18/ev name=train
echo EVDONE
