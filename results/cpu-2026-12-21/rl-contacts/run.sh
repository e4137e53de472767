# RAM-PPO with contacts that do not end a training episode (env.mode=eval: the sparse collision
# penalty on each new contact, the dense one every step), from the wide-style BC in the wide
# styles, 35 CPU minutes (2-core CPU, 2026-12-21): every stuck held-out benchmark episode is
# a state after a contact, which a training episode that ends at the contact never shows RL.
# Then the quick suite held-out, paired against the BC's full-suite episodes (same episodes).
set -x
export JAX_PLATFORMS=cpu
D=results/cpu-2026-12-21/rl-contacts
P=results/cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack
W=${W:-/tmp/rlc}
s2e finetune policy=$P mode=ram envs=32 iterations=100000 ppo.minibatches=2 ppo.reward_scale=0.01 init_log_std=-2.0 env.task=mixed env.scene.train_styles=wide env.mode=eval checkpoint_every=10 keep=2 out_dir=$W name=contacts max_minutes=35
R=$(ls -d $W/contacts-* | tail -1)
gzip -n -c $R/metrics.jsonl > $D/metrics_contacts.jsonl.gz
s2e export $R out=$W/rl_contacts.msgpack
s2e eval --preset quick image_size=64 references= plots_per_task=0 policy=contacts=$W/rl_contacts.msgpack out_dir=$W/ev name=heldout
gzip -n -c $(ls -d $W/ev/heldout-* | tail -1)/episodes.jsonl > $D/episodes_heldout_quick.jsonl.gz
python -m experiments.paired_success results/cpu-2026-12-19/bc-wide-cls10/episodes_heldout_full.jsonl $D/episodes_heldout_quick.jsonl a=wide b=contacts out=$D/paired_heldout_quick.md
# the same quick suite's episodes in the wide train styles (where it trained), BC and RL in one run
s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train bench.train_styles=wide policy=wide=$P policy=contacts=$W/rl_contacts.msgpack out_dir=$W/ev name=trainwide
gzip -n -c $(ls -d $W/ev/trainwide-* | tail -1)/episodes.jsonl > $D/episodes_trainwide_quick.jsonl.gz
python -m experiments.paired_success $D/episodes_trainwide_quick.jsonl a=wide b=contacts out=$D/paired_trainwide_quick.md
