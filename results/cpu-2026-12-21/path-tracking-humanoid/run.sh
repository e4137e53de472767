# Issue 18 item 6: the hierarchy's path tracking for the humanoid on its simulated legs under
# the shipped G1 walking policy (150.7M steps), the same protocol as
# results/cpu-2026-12-17/path-tracking/ (the first 10 m of 32 held-out routes, points at 0.6 m/s).
set -x
export JAX_PLATFORMS=cpu
D=results/cpu-2026-12-21/path-tracking-humanoid
python -m experiments.path_tracking robots=humanoid locomotion=legged out_dir=/tmp/pth out=$D/tracking_humanoid_legged.md
