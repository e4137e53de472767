#!/bin/bash
# Issue 18: train the joystick locomotion policy of ROBOT (quadruped | humanoid) with brax PPO
# on one GPU, time-boxed at MIN minutes (checkpoints every tenth of the run), resumed from the
# run carried as .devrun/ROBOT if there is one; the run folder (policy.msgpack + policy.json
# card when finished, checkpoints, metrics.jsonl, tb) comes back under $OUT/run; EVAL20=1
# adds the 20 s tracking eval with pushes. EXTRA adds train overrides, e.g. the slow-end lever
# of issue 18: EXTRA="env.reward.tracking_lin_vel_fine=1.0" (exp(-err^2 / 0.02) beside the
# sigma-0.25 term).
BUDGET=${BUDGET:-575} W=${W:-.whl} source experiments/device/common.sh
ROBOT=${ROBOT:-quadruped}; RES=""
# FROM=<run folder in the tree, with its checkpoints/> resumes a tracked run (its checkpoint restored
# from git as its CHECKPOINT.md says, e.g. results/gpu-2026-12-21/humanoid-loco/run,
# its metrics gzipped) without carrying a second copy.
RUN_IN=${FROM:-.devrun/$ROBOT}
if [ -d $RUN_IN ]; then mkdir -p /tmp/runs; rm -rf /tmp/runs/loco-$ROBOT-carried
  cp -r $RUN_IN /tmp/runs/loco-$ROBOT-carried; RES="resume=/tmp/runs/loco-$ROBOT-carried"
  [ -f $RUN_IN/metrics.jsonl.gz ] && gunzip -f /tmp/runs/loco-$ROBOT-carried/metrics.jsonl.gz; fi
[ -n "$RES" ] || [ ! -d /tmp/runs ] || R0=$(ls -d /tmp/runs/loco-$ROBOT-* 2>/dev/null | tail -1)
[ -n "$R0" ] && RES="resume=$R0"
timeout $(left 570) $S2E locomotion train robot=$ROBOT out_dir=/tmp/runs name=loco-$ROBOT \
  max_minutes=${MIN:-7} $RES $EXTRA 2>&1 | grep -v -i warp | tr '\r' '\n' | grep -v "it/s\|s/it" | tail -8 | tee -a $L
t train
R=$(ls -dt /tmp/runs/loco-$ROBOT-* | head -1); echo "run $R" | tee -a $L
python3 - "$R" <<'PY' | tee -a $L
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1] + "/metrics.jsonl")]
for r in rows:
    keep = {k: v for k, v in r.items() if k in ("step", "wall_s", "compile_s", "env_steps_per_s",
            "training/sps", "episode/sum_reward", "episode/tracking_error_v", "episode/fall",
            "episode/length") or k.startswith("final/")}
    if len(keep) > 2: print(keep)
PY
mkdir -p $OUT/run; cp -r $R/. $OUT/run/; rm -rf $OUT/run/.lock
# EVAL20=1: the acceptance eval (20 s episodes with pushes, 256 worlds per command)
if [ -n "$EVAL20" ] && [ -f $R/policy.msgpack ]; then
  timeout $(left 150) $S2E locomotion eval $R/policy.msgpack worlds=256 seconds=20 \
    out=$OUT/run/eval_20s_pushes.json 2>&1 | grep -v -i warp | tail -12 | tee -a $L
  t eval20
fi
ls -la $OUT/run $OUT/run/checkpoints
