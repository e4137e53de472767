# Obstacle vs paving colour per style set (model-free, CPU, 2026-12-20)
JAX_PLATFORMS=cpu python -m experiments.obstacle_contrast scenes=200 out_dir=/tmp/s30/oc out=results/cpu-2026-12-20/obstacle-contrast/contrast.md
