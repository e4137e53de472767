# NavBench-MJX (full suite, 416 held-out episodes, CPU) of the best BC (more-data-3x-4500) and
# the straight-to-goal reference, with the episode's goal (the benchmark) and with route goals
# (`bench.goals=route`: the next waypoint of the planned route), then the paired tables
# (`python experiments/../results/.../paired.py`, below) over all routes, straight and crossing
set -ex
export JAX_PLATFORMS=cpu
P=results/cpu-2026-12-18/more-data-3x-4500/bc_base3x_4500.msgpack
W=${W:-/tmp/rgf}
s2e eval references=straight plots_per_task=1 bench.goals=route policy=bc=$P out_dir=$W name=route
s2e eval references=straight plots_per_task=1 policy=bc=$P out_dir=$W name=final
D=$(dirname "$0")
cp $(ls -d $W/route-* | tail -1)/episodes.jsonl $D/episodes_route.jsonl
cp $(ls -d $W/final-* | tail -1)/episodes.jsonl $D/episodes_final.jsonl
python $D/paired.py $D > $D/paired.md
