#!/bin/bash
# Device call for issue 8 (written 2026-12-14, fourth session; not run yet: no kind with
# several GPUs has been lent): data-parallel scaling of RAM-PPO and of the pretraining step
# on every GPU of one host, the one-GPU baseline in the same call. Run it on
# nvidia-h100-x2/x4/x8 with carry [".whlmin"]. DEVICES picks the counts (default 1 2 4 8
# capped at the host's GPUs); WORLDS the worlds per GPU.
BUDGET=${BUDGET:-580} source experiments/device/common.sh
N=$(nvidia-smi -L | wc -l)
D=$(for d in ${DEVICES:-1 2 4 8}; do [ $d -le $N ] && echo $d; done | paste -sd,)
echo "gpus: $N, device counts: $D" | tee -a $L
timeout $(left 380) $S2E bench ppo out_dir=/tmp/runs worlds=${WORLDS:-4096} devices=$D iterations=2 finetune.ppo.minibatches=32 finetune.dtype=bfloat16 2>&1 | grep '^{' | tee -a $L; t bench_ppo
timeout $(left 190) $S2E bench pretrain out_dir=/tmp/runs models=small batch_sizes=256 dtypes=bfloat16 devices=$D 2>&1 | grep '^{' | tee -a $L; t bench_pretrain
ls -la $OUT
