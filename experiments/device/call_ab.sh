#!/bin/bash
# One command timed twice in one call on one card: the baseline's code (.baseline/, made by
# make_baseline.sh REV and carried) first, then the working tree's. Rows under $OUT/log.txt,
# each prefixed "base <rev>" or "head". ARGS is the s2e command line, EACH its time box, e.g.
#   ARGS="bench pretrain models=paper batch_sizes=64 dtypes=bfloat16 steps=10" \
#     W=.whlrl bash experiments/device/call_ab.sh      # carry [".whlrl", ".baseline"]
# The two share the machine's compilation cache: compare step times, not compile times.
# FLAGS="--xla_..." adds a third row: the working tree's code again with those XLA_FLAGS
# (another compile: the flags are part of the cache key), e.g. CUDA-graph capture of whole
# while loops (the env's substep scan, issue 20.1; XLA's default capture stops at them):
#   FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE"
# MORE="key=value ..." adds a last row: the working tree's code with ARGS plus MORE, e.g.
#   MORE="env.camera.render_nearest=8"      # the renderer's per-frame culling (issue 20.1)
# ROWS picks and orders the rows (default "base head flags more", the last two when set), e.g.
# ROWS="head more" on a machine that may be taken back: a shorter call, the rest on the warm one.
BUDGET=${BUDGET:-570} W=${W:-.whlrl} source experiments/device/common.sh
ROWS=${ROWS:-base head ${FLAGS:+flags} ${MORE:+more}}
[[ " $ROWS " != *" base "* ]] || [ -f .baseline/REV ] || { echo "no .baseline/: run experiments/device/make_baseline.sh REV and carry it" | tee -a $L; exit 1; }
: "${ARGS:?ARGS: the s2e command line to time}"
REV=$(cut -d' ' -f1 .baseline/REV 2>/dev/null || echo none)
for V in $ROWS; do
  X=${XLA_FLAGS:-}; A=$ARGS
  if [ $V = base ]; then D=$PWD/.baseline; TAG="base $REV"; else D=$PWD; TAG=head; fi
  if [ $V = flags ]; then X="$X $FLAGS"; TAG="head+flags"; echo "flags: $FLAGS" | tee -a $L; fi
  if [ $V = more ]; then A="$ARGS $MORE"; TAG="head+$MORE"; fi
  # python -m puts the current folder first on sys.path: run from the code's own folder
  (cd $D && XLA_FLAGS="$X" PYTHONPATH=$D:/tmp/site timeout $(left ${EACH:-270}) \
     python3 -m s2e_jax.cli $A) > $OUT/row.txt 2>&1
  grep -o '{.*}' $OUT/row.txt | grep -v '"stage"' | sed "s/^/$TAG /" | tee -a $L
  grep -q '{"' $OUT/row.txt || { echo "$TAG: no row; its last lines:"; tail -5 $OUT/row.txt; } \
    | tee -a $L
  t "$TAG"
done
