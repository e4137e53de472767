# The Discrete row's diagnosis (RESULTS.md, 2026-12-22): is Discrete's held-out edge over BC
# its speed? bc_wide on the NavBench-MJX full suite held-out with its waypoints x 0.85
# (`s2e eval speed=`: forward speed x 0.85 at the same turn rate; Discrete drove 0.86 x BC's
# speed on their shared successes), paired against bc_wide's own episodes. This 2-core CPU.
set -x
export JAX_PLATFORMS=cpu
V=results/cpu-2026-12-19/bc-wide-cls10
D=results/cpu-2026-12-22/speed
W=${W:-/tmp/s38}
s2e eval references= plots_per_task=0 policy=bc-slow=$V/bc_wide.msgpack speed=0.85 out_dir=$W/ev name=slow
E=$(ls -d $W/ev/slow-* | tail -1)
cp $E/results.md $D/results_heldout_bc_x0.85.md
gzip -n -c $E/episodes.jsonl > $D/episodes_heldout_full_bc_x0.85.jsonl.gz
python -m experiments.paired_success $V/episodes_heldout_full.jsonl.gz $D/episodes_heldout_full_bc_x0.85.jsonl.gz a=wide b=bc-slow out=$D/paired_heldout_full_bc_x0.85.md
