set -x
cd /work/main; export JAX_PLATFORMS=cpu
while ! grep -q TRAINDONE /tmp/data4/run.log; do sleep 10; done
C=/tmp/eff/runs/bc-cnn64-20261217-035353/policy.msgpack
for R in /tmp/data4/runs/bc-cnn64-d4-*; do .venv/bin/s2e export $R out=$R/policy.msgpack; done
A=$(ls -d /tmp/data4/runs/bc-cnn64-d4-s1500-*); B=$(ls -d /tmp/data4/runs/bc-cnn64-d4-s3000-*)
for SPLIT in heldout train; do
  time .venv/bin/s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=$SPLIT "policy=cnn=$C,d4s1500=$A/policy.msgpack,d4s3000=$B/policy.msgpack" out_dir=/tmp/data4/ev name=$SPLIT
done
echo ALLDONE
