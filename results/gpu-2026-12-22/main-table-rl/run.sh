# Issue 19.4, the main table's last two rows: DecFT-RL (PPO on the decoder only, the base's
# encoder frozen) from the wide-style BC (bc_wide), and PPO from scratch (S2E-PPO: BC's
# architecture, random init, the whole model trained), each one 8.5-min call on one H100
# (2026-12-22, thirty-ninth session), in the wide train styles, exported, then NavBench-MJX
# full suite held-out (416 episodes, deterministic, this 2-core CPU), paired against bc_wide.
# GPU (each one call; the exports are rl_decft_231.msgpack and rl_scratch_56.msgpack here):
#   BC=results/cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack W=.whlrl METHOD=decft STAGE=train \
#     RL_MIN=8.5 EXPORT=1 EXTRA="env.scene.train_styles=wide" NAME=decft BUDGET=585 \
#     bash experiments/device/call_full.sh
#   the same with METHOD=scratch NAME=scratch and EXTRA adding BC's architecture:
#     model.image_size=64 model.cnn_widths=16,32,64 model.d_model=64 model.heads=4
#     model.encoder_layers=2 model.decoder_layers=2 model.context=2 model.num_anchors=8
# The two exports left the tree after this eval: POLICY_rl_*.md here say how to get them back.
set -x
export JAX_PLATFORMS=cpu
V=results/cpu-2026-12-19/bc-wide-cls10
M=results/cpu-2026-12-22/main-table
D=results/gpu-2026-12-22/main-table-rl
W=${W:-/tmp/s39}
for L in decft scratch; do P=$(ls $D/rl_${L}_*.msgpack)
  s2e eval references= plots_per_task=0 policy=$L=$P out_dir=$W/ev name=$L > $W/eval_$L.log 2>&1 &
done
wait
for L in decft scratch; do
  E=$(ls -d $W/ev/$L-* | tail -1)
  cp $E/results.md $D/results_heldout_$L.md
  gzip -n -c $E/episodes.jsonl > $D/episodes_heldout_full_$L.jsonl.gz
  python -m experiments.paired_success $V/episodes_heldout_full.jsonl.gz $D/episodes_heldout_full_$L.jsonl.gz a=wide b=$L out=$D/paired_heldout_full_$L.md
done
python -m experiments.main_table methods=bc=$V/episodes_heldout_full.jsonl.gz,bc-single=$M/episodes_heldout_full_bc-single.jsonl.gz,discrete=$M/episodes_heldout_full_discrete.jsonl.gz,sft=results/cpu-2026-12-22/sft/episodes_heldout_full_sft.jsonl.gz,decft=$D/episodes_heldout_full_decft.jsonl.gz,ppo-scratch=$D/episodes_heldout_full_scratch.jsonl.gz,full=results/cpu-2026-12-21/rl-widebc-340-cpu/episodes_heldout_full_340_cpu.jsonl.gz,straight=results/cpu-2026-12-19/bc-cls-weight/episodes_heldout_full.jsonl.gz:straight out=$D/main_table.md
