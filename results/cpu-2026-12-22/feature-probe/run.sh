# Does the frozen camera pathway tell an obstacle ahead, in the train styles and held-out?
# experiments/feature_probe.py on the expert's states (obstacle + both tasks, 26 scenes),
# for the wide-style BC (the base of the Full and DecFT-RL rows; wide train styles) and for
# cls10 (narrow train styles, where RL from it learned the obstacles). This 2-core CPU.
set -x
export JAX_PLATFORMS=cpu
D=results/cpu-2026-12-22/feature-probe
python -m experiments.feature_probe policy=results/cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack train_styles=wide out_dir=/tmp/s39/probe out=$D/probe_bc_wide.md
python -m experiments.feature_probe policy=results/cpu-2026-12-19/bc-cls-weight/bc_cls10.msgpack train_styles=narrow out_dir=/tmp/s39/probe out=$D/probe_cls10_narrow.md
python -m experiments.feature_probe policy=results/cpu-2026-12-19/bc-cls-weight/bc_cls10.msgpack train_styles=wide out_dir=/tmp/s39/probe out=$D/probe_cls10_wide.md
python -m experiments.feature_probe policy=results/cpu-2026-12-19/bc-wide-cls10/bc_wide.msgpack train_styles=wide near=1.5 out_dir=/tmp/s39/probe out=$D/probe_bc_wide_near1.5.md   # the label at 1.5 m (a sensitivity check)
