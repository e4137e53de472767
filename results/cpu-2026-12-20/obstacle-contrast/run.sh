# Obstacle vs paving colour per style set (model-free, CPU, 2026-12-20)
JAX_PLATFORMS=cpu python -m experiments.obstacle_contrast scenes=200 out_dir=/tmp/s30/oc out=results/cpu-2026-12-20/obstacle-contrast/contrast.md
# thirty-first session (same date): the default adds the wide styles with
# env.scene.obstacle_luma_min=0.1 (no obstacle left within 0.1 of its paving's luma)
JAX_PLATFORMS=cpu python -m experiments.obstacle_contrast out_dir=/tmp/oc31 out=results/cpu-2026-12-20/obstacle-contrast/contrast_luma_floor.md
