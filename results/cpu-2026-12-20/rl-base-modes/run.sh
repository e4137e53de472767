# The GPU RAM-PPO policy of ../../gpu-2026-12-19/rl-cls10 held-out with the BC base's mode
# weights (`eval rl_modes=base`: every RAM gate off for the mode logits, the finetuned
# trajectories of the chosen mode): is the held-out loss of that run its mode choice or its
# trajectories? CPU, NavBench-MJX full suite, paired against cls10's CPU episodes; the run
# also evaluates the wide-style BC of ../../cpu-2026-12-19/bc-wide-cls10 (its held-out row).
# The mixture table: BC, RL under BC's modes and the wide-style BC, held-out, 13 scenes.
set -x
export JAX_PLATFORMS=cpu
C=results/cpu-2026-12-19/bc-cls-weight
G=results/gpu-2026-12-19/rl-cls10
V=results/cpu-2026-12-19/bc-wide-cls10
D=results/cpu-2026-12-20/rl-base-modes
W=${W:-/tmp/s29}
s2e eval references= plots_per_task=0 rl_modes=base policy=wide=$V/bc_wide.msgpack,full_base=$G/rl_full.msgpack out_dir=$W/ev name=heldout
E=$(ls -d $W/ev/heldout-* | tail -1)
cp $E/results.md $D/results_heldout.md
grep '"controller": "full_base"' $E/episodes.jsonl > $D/episodes_heldout_full.jsonl
grep '"controller": "wide"' $E/episodes.jsonl > $V/episodes_heldout_full.jsonl
python -m experiments.paired_success $C/episodes_heldout_full.jsonl $D/episodes_heldout_full.jsonl a=cls10 b=full_base out=$D/paired_heldout_full.md
python -m experiments.paired_success $C/episodes_heldout_full.jsonl $V/episodes_heldout_full.jsonl a=cls10 b=wide out=$V/paired_heldout_full.md
python -m experiments.mixture_stats policy=bc=$C/bc_cls10.msgpack,full_base=$G/rl_full.msgpack,wide=$V/bc_wide.msgpack rl_modes=base split=heldout scenes=13 out=$D/mixture_heldout.md
