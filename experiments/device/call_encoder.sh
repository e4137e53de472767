#!/bin/bash
# Issue 19 item 2: does the frozen ImageNet EfficientNet-Lite0 carry BC to the held-out styles?
# Expert data in the narrow train styles, then two `small` BCs on it that differ only in the
# encoder (the CNN trained with the policy; EfficientNet-Lite0 frozen, features ENC_FEATURES,
# default s8 = an 8x8 map at 64x64), then NavBench-MJX (most likely trajectory) of both in
# one eval run per split (held-out styles, train styles) with the paired test. STEPS /
# PRE_MIN as call_bc.sh (the same for both). Policies come back in 15 MB parts.
# Prepare here, then carry [".whlmin", ".devw"]:
#   ../shared/device/fetch_wheels.sh && mkdir -p .whlmin .devw && cp .whl/*.whl .whlmin/ &&
#   rm .whlmin/{pyopengl,glfw,websockets,mujoco_studio,mujoco_studio_wasm}-*.whl &&
#   cp $(.venv/bin/python -c "from s2e_jax.models.efficientnet import packaged_weights as p; print(p())") .devw/
BUDGET=${BUDGET:-575} source experiments/device/common.sh
WEIGHTS=$(ls .devw/efficientnet-lite0-*.pth | head -1)
[ -f "$WEIGHTS" ] || { echo "no .devw/efficientnet-lite0-*.pth carried" | tee -a $L; exit 1; }
for half in "empty,both" "obstacle,pedestrian"; do
  timeout $(left 120) $S2E collect out=/tmp/data/narrow-${half%%,*} tasks=$half styles=narrow episodes_per_task=${EPT:-192} worlds=192 steps=200 overwrite=true 2>&1 | grep -v -i warp | grep -v "it/s" | tail -2 | tee -a $L; t collect_${half%%,*}
done
SRC=$(ls -d /tmp/data/narrow-*/MANIFEST.json | xargs -n1 dirname | paste -sd,); echo "sources: $SRC" | tee -a $L
pretrain() {  # pretrain NAME OVERRIDES...
  local name=$1; shift
  PT=$(awk "BEGIN{print int(${PRE_MIN:-2.6}*60+80)}")
  timeout $(left $PT) $S2E pretrain --preset small name=bc-$name out_dir=/tmp/runs data.sources=$SRC steps=${STEPS:-3000} max_minutes=${PRE_MIN:-2.6} warmup=200 log_every=100 checkpoint_every=1000 eval_every=1000 eval_batches=4 "$@" 2>&1 | grep -v -i warp | grep -v "it/s" | tail -4 | tee -a $L; t pretrain_$name
  P=$(ls -d /tmp/runs/bc-$name-* | tail -1); cp $P/metrics.jsonl $OUT/pretrain_${name}_metrics.jsonl
  $S2E export $P out=/tmp/bc_$name.msgpack 2>&1 | tail -1 | tee -a $L
  split -b 15M /tmp/bc_$name.msgpack $OUT/bc_$name.part-; }
pretrain cnn
pretrain effnet model.encoder=efficientnet_lite0 model.encoder_weights=$WEIGHTS model.effnet_features=${ENC_FEATURES:-s8}
for S in heldout train; do
  timeout $(left 170) $S2E eval out_dir=/tmp/rl name=encoder-$S bench.split=$S --policy cnn=/tmp/bc_cnn.msgpack --policy effnet=/tmp/bc_effnet.msgpack references= plots_per_task=0 2>&1 | grep -v -i warp | grep -v "it/s" | tail -8 | tee -a $L; t eval_$S
  E=$(ls -d /tmp/rl/encoder-$S-* | tail -1); cp $E/results.md $OUT/navbench_encoder_$S.md; cp $E/episodes.jsonl $OUT/episodes_encoder_$S.jsonl
  python3 -m experiments.paired_success $E/episodes.jsonl a=cnn b=effnet out_dir=/tmp/rl out=$OUT/paired_encoder_$S.md 2>&1 | tail -8 | tee -a $L
done
ls -la $OUT
