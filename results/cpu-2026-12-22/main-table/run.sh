# Issue 19.4, the main table's BC-Single and Discrete rows at the size of the wide-style BC
# (bc_wide, ../../cpu-2026-12-19/bc-wide-cls10, the BC that the one held-out RL gain started
# from): the same collect command and seed (its data, bit for bit on the CPU), the same BC
# config, steps, cls_weight and seed, only the model's variant changed (single: one anchor,
# one Gaussian; discrete: 8 anchors, the anchor itself as the trajectory). Then NavBench-MJX
# full suite held-out (416 episodes, deterministic on the CPU), paired against bc_wide.
# bc_single / bc_discrete.msgpack left the tree after their eval: POLICY_bc_*.md here say how to get them back.
set -x
export JAX_PLATFORMS=cpu
B=results/cpu-2026-12-17/encoder/config_cnn.json
V=results/cpu-2026-12-19/bc-wide-cls10
D=results/cpu-2026-12-22/main-table
W=${W:-/tmp/s37}
[ -f $W/train_wide/MANIFEST.json ] || s2e collect tasks=empty,obstacle,pedestrian,both episodes_per_task=120 worlds=40 steps=200 seed=2 styles=wide out=$W/train_wide
s2e pretrain --config $B data.sources=$W/train_wide eval_batches=4 out_dir=$W/bc name=bc-single steps=4500 keep=3 max_minutes=60 cls_weight=10.0 model.variant=single model.num_anchors=1 &
s2e pretrain --config $B data.sources=$W/train_wide eval_batches=4 out_dir=$W/bc name=bc-discrete steps=4500 keep=3 max_minutes=60 cls_weight=10.0 model.variant=discrete &
wait
for M in single discrete; do
  R=$(ls -d $W/bc/bc-$M-* | tail -1)
  s2e export $R out=$W/bc_$M.msgpack
  gzip -n -c $R/metrics.jsonl > $D/metrics_bc_$M.jsonl.gz
done
# the two evals as separate processes (one per policy, side by side on the 2 cores)
for M in single discrete; do L=$([ $M = single ] && echo bc-single || echo discrete)
  s2e eval references= plots_per_task=0 policy=$L=$W/bc_$M.msgpack out_dir=$W/ev name=$M > $W/eval_$M.log 2>&1 &
done
wait
for M in single discrete; do L=$([ $M = single ] && echo bc-single || echo discrete)
  E=$(ls -d $W/ev/$M-* | tail -1)
  cp $E/results.md $D/results_heldout_$L.md
  gzip -n -c $E/episodes.jsonl > $D/episodes_heldout_full_$L.jsonl.gz
  python -m experiments.paired_success $V/episodes_heldout_full.jsonl.gz $D/episodes_heldout_full_$L.jsonl.gz a=wide b=$L out=$D/paired_heldout_full_$L.md
done
# the table: BC, BC-Single, Discrete, Full (the 340-iteration RL policy from bc_wide, CPU eval)
# and straight-to-goal on the same 416 episodes
python -m experiments.main_table methods=bc=$V/episodes_heldout_full.jsonl.gz,bc-single=$D/episodes_heldout_full_bc-single.jsonl.gz,discrete=$D/episodes_heldout_full_discrete.jsonl.gz,full=results/cpu-2026-12-21/rl-widebc-340-cpu/episodes_heldout_full_340_cpu.jsonl.gz,straight=results/cpu-2026-12-19/bc-cls-weight/episodes_heldout_full.jsonl.gz:straight out=$D/main_table.md
