#!/bin/bash
# Issue 20.3, the loader must not starve the step (2026-12-23): the `small` pretraining loop's
# samples/s against the step alone, same card, one call. `s2e bench data` writes synthetic
# shards (the real format: ArrayRecord frames + index, 64x64 raw) and times the loader on them;
# `s2e pretrain --preset small` (index frames on the device, 8 grain workers, batch 256,
# float32) trains on them for STEPS steps (max_minutes only as a cap: its clock counts setup
# and compile, which took 113 s to the first step on a fresh H200, 2026-12-23); `s2e bench
# pretrain` times the same model, batch and dtype on a synthetic device batch. The ratio (median of the loop's logged rates
# after its first two, over the step's) goes to $OUT/log.txt, where the run's time before its
# first step went (the first row's setup/* phases) and where the loop's main thread spends a
# step (host/* ms per step, medians; 2026-12-24: the loop at 72.5% of the step on an H200).
#   W=.whlmin bash experiments/device/call_pretrain_loop.sh     # carry [".whlmin"]
BUDGET=${BUDGET:-480} W=${W:-.whlmin} source experiments/device/common.sh
DT=${DTYPE:-float32}
timeout $(left 90) $S2E bench data out_dir=/tmp/runs workers=[0,2,8] modes=index loader.batch_size=256 \
  loader.threads=16 batches=10 trajectories=${TRAJ:-200} steps=120 2>&1 | grep '^{' | tee -a $L
t bench_data
SRC=$(dirname $(ls /tmp/runs/bench-data-*/synthetic/MANIFEST.json | head -1))
timeout $(left 280) $S2E pretrain --preset small out_dir=/tmp/runs data.sources=$SRC \
  model.dtype=$DT steps=${STEPS:-2500} max_minutes=${PRE_MIN:-5} log_every=100 eval_every=100000 \
  checkpoint_every=100000 2>&1 | grep -v "it/s" | tail -3 | tee -a $L
t pretrain
M=$(ls /tmp/runs/pretrain-*/metrics.jsonl | head -1); cp $M $OUT/pretrain_metrics.jsonl
timeout $(left 120) $S2E bench pretrain out_dir=/tmp/runs models=small batch_sizes=256 \
  dtypes=$DT steps=50 2>&1 | grep '^{' | tee $OUT/bench_pretrain.log | tee -a $L
t bench_pretrain
python3 - $M $OUT/bench_pretrain.log <<'EOF' | tee -a $L
import json, statistics, sys
rows = [json.loads(x) for x in open(sys.argv[1])]
rates = [r["samples_per_s"] for r in rows if "samples_per_s" in r]
print(json.dumps({k: v for k, v in rows[0].items() if k.startswith("setup/")}))
step = json.loads(open(sys.argv[2]).readline())["samples_per_s"]
loop = statistics.median(rates[2:] or rates[-1:])
print(json.dumps({"loop_samples_per_s": loop, "logged": len(rates), "step_samples_per_s": step,
                  "loop_over_step": loop / step}))
# where the loop's main thread spent a step (medians over the same windows; since 2026-12-24)
logged = [r for r in rows if "samples_per_s" in r]  # the last row is the final eval's
host = {k: statistics.median(r[k] for r in logged[2:] or logged[-1:])
        for k in logged[-1] if k.startswith("host/")}
print(json.dumps({**host, "step_ms": 256e3 / step, "loop_ms": 256e3 / loop}))
EOF
