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
# the train styles (quick suite, 104 episodes): RL under BC's modes and under its own, paired
# against cls10's quick train-style episodes (the same command)
s2e eval --preset quick image_size=64 references= bench.split=train rl_modes=base policy=full_base=$G/rl_full.msgpack out_dir=$W/ev name=trainbase
cp $(ls -d $W/ev/trainbase-* | tail -1)/episodes.jsonl $D/episodes_train_quick_base.jsonl
s2e eval --preset quick image_size=64 references= bench.split=train policy=full=$G/rl_full.msgpack out_dir=$W/ev name=trainpol
cp $(ls -d $W/ev/trainpol-* | tail -1)/episodes.jsonl $D/episodes_train_quick_policy.jsonl
python -m experiments.paired_success $C/episodes_train_quick.jsonl $D/episodes_train_quick_base.jsonl a=cls10 b=full_base out=$D/paired_train_quick_base.md
python -m experiments.paired_success $C/episodes_train_quick.jsonl $D/episodes_train_quick_policy.jsonl a=cls10 b=full out=$D/paired_train_quick_policy.md
python -m experiments.paired_success $D/episodes_train_quick_policy.jsonl $D/episodes_train_quick_base.jsonl a=full b=full_base out=$D/paired_train_quick_policy_vs_base.md
# the same RL policy with its own modes, held-out on the CPU (the GPU figure is 0.125 against
# the GPU BC's 0.368): the same-backend pair for RL under BC's modes
s2e eval references= plots_per_task=0 policy=full=$G/rl_full.msgpack out_dir=$W/ev name=heldoutpol
cp $(ls -d $W/ev/heldoutpol-* | tail -1)/episodes.jsonl $D/episodes_heldout_full_policy.jsonl
python -m experiments.paired_success $C/episodes_heldout_full.jsonl $D/episodes_heldout_full_policy.jsonl a=cls10 b=full out=$D/paired_heldout_full_policy.md
python -m experiments.paired_success $D/episodes_heldout_full_policy.jsonl $D/episodes_heldout_full.jsonl a=full b=full_base out=$D/paired_heldout_full_policy_vs_base.md
