set -x
cd /work/main
export JAX_PLATFORMS=cpu
time .venv/bin/s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=40 worlds=40 steps=200 out=/tmp/sw18/train
time .venv/bin/s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=10 worlds=40 steps=200 split=heldout seed=11 out=/tmp/sw18/heldout
echo COLLECTDONE
