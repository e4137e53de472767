# Issue 19.3 without GPU kernel noise: the 340-iteration RL policy from bc_wide (wide styles,
# one H200, 2026-12-20; its held-out GPU eval 0.387 -> 0.442, 48 / 25, p = 0.010, default
# kernels) on the CPU, whose eval repeats bit for bit, full held-out suite, paired against
# bc_wide's CPU episodes of ../../cpu-2026-12-19/bc-wide-cls10 (same backend, same command),
# as the 206-iteration policy was on 2026-12-20 (44 / 20, p = 0.004). 2-core CPU.
set -x
export JAX_PLATFORMS=cpu
D=results/cpu-2026-12-21/rl-widebc-340-cpu
V=results/cpu-2026-12-19/bc-wide-cls10
P=results/gpu-2026-12-20/rl-widebc-long/rl_widebc_340.msgpack
W=${W:-/tmp/w340}
s2e eval references= plots_per_task=0 policy=widebc340=$P out_dir=$W/ev name=heldout340
gzip -n -c $(ls -d $W/ev/heldout340-* | tail -1)/episodes.jsonl > $D/episodes_heldout_full_340_cpu.jsonl.gz
zcat $V/episodes_heldout_full.jsonl.gz | sed 's/"controller": "wide"/"controller": "bc"/' > $W/bcw.jsonl
python -m experiments.paired_success $W/bcw.jsonl $D/episodes_heldout_full_340_cpu.jsonl.gz a=bc b=widebc340 out=$D/paired_heldout_full_340_cpu.md
