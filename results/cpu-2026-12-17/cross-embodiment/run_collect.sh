set -x
cd /work/main; export JAX_PLATFORMS=cpu
while ! grep -q ALLDONE /tmp/xemb/run.log; do sleep 10; done
time .venv/bin/s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=40 worlds=40 steps=200 robot=quadruped locomotion=legged out=/tmp/mixed/quad
time .venv/bin/s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=40 worlds=40 steps=200 robot=humanoid out=/tmp/mixed/human
echo COLLECTDONE
