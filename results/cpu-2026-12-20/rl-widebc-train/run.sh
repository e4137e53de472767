# The train-style table of the wide-style RAM-PPO policy (../../gpu-2026-12-20/rl-widebc, 57
# iterations in the wide train styles) against its BC (../../cpu-2026-12-19/bc-wide-cls10):
# CPU, quick suite (104 episodes) in the wide train styles (`bench.split=train
# bench.train_styles=wide`, the styles both were trained in), most likely trajectory,
# paired on the same episodes. (`bench.train_styles=wide` was added for this run.)
set -x
export JAX_PLATFORMS=cpu
V=results/cpu-2026-12-19/bc-wide-cls10
G=results/gpu-2026-12-20/rl-widebc
D=results/cpu-2026-12-20/rl-widebc-train
W=${W:-/tmp/s30}
s2e eval --preset quick image_size=64 references= plots_per_task=0 bench.split=train bench.train_styles=wide policy=bc=$V/bc_wide.msgpack,widebc=$G/rl_widebc.msgpack out_dir=$W/ev name=train
E=$(ls -d $W/ev/train-* | tail -1)
cp $E/results.md $D/results_train_quick.md
gzip -n -c $E/episodes.jsonl > $D/episodes_train_quick.jsonl.gz
python -m experiments.paired_success $D/episodes_train_quick.jsonl.gz a=bc b=widebc out=$D/paired_train_quick.md
