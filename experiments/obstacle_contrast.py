"""How far the obstacles stand out from the paving in each style set: a model-free check on
the scene layouts (CPU, under a minute).

    python -m experiments.obstacle_contrast [scenes=200] [out=contrast.md]

The policy sees RGB only, and the obstacles keep their per-kind colours (train or held-out
set, envs/scene.py) while the paving colour follows the palette. Per style set (held-out,
the narrow train styles, the wide train styles; the suite's obstacle-task layouts of
``scenes`` streets, one route each), over every active obstacle (boxes and round ones):

- ``colour``: the Euclidean RGB distance between the obstacle's colour and the paving's
  (median, 10th percentile, and the share below 0.1);
- ``luma``: the absolute difference of their Rec. 601 luma (0.299 R + 0.587 G + 0.114 B;
  median, and the share below 0.05: an obstacle a grey-level view barely separates).

A last row shows the wide train styles with ``env.scene.obstacle_luma_min=luma_min`` (the
obstacles pushed to at least that luma difference from their paving; ``luma_min=0`` leaves
the row out).

Colours before lighting (the renderer's shading and the palette's light gain scale both
surfaces alike). The table goes to ``runs/obstacle-contrast-<stamp>/contrast.md`` beside its
config.json (and to ``out``, if given).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from envs import scene
from experiments import report
from s2e_jax import cli, evaluate
from s2e_jax.config import ConfigError

LUMA = np.array(scene.LUMA)            # Rec. 601, as the scene's luma floor uses
STYLES = (("held-out (the benchmark)", "heldout", "narrow"), ("train, narrow", "train", "narrow"),
          ("train, wide", "train", "wide"))


@dataclasses.dataclass(frozen=True)
class ObstacleContrastConfig:
    name: str = "obstacle-contrast"
    out_dir: str = "runs"
    scenes: int = 200                  # streets per style set (obstacle task, one route each)
    luma_min: float = 0.1              # the last row's env.scene.obstacle_luma_min (0: no row)
    out: str = ""                      # also write the table to this file


def presets() -> dict[str, ObstacleContrastConfig]:
    return {"default": ObstacleContrastConfig()}


COMMAND = cli.Command("experiments.obstacle_contrast", __doc__.split("\n")[0],
                      "experiments.obstacle_contrast:presets", "experiments.obstacle_contrast:run")


def contrast(obstacle_rgb: np.ndarray, paving_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle colours ``[N, 3]`` against their paving colours ``[N, 3]`` -> (RGB distance
    ``[N]``, absolute luma difference ``[N]``)."""
    diff = obstacle_rgb - paving_rgb
    return np.linalg.norm(diff, axis=-1), np.abs(diff @ LUMA)


def pairs(split: str, train_styles: str, scenes: int,
          luma_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Every active obstacle of the suite's obstacle-task layouts in these styles -> (its
    colour ``[N, 3]``, its street's paving colour ``[N, 3]``)."""
    import jax

    eps = evaluate.suite(evaluate.NavBenchConfig(scenes=scenes, routes=1), ("obstacle",))
    env = evaluate.bench_env(split=split, train_styles=train_styles)
    env = dataclasses.replace(env, scene=dataclasses.replace(env.scene,
                                                             obstacle_luma_min=luma_min))
    lay = jax.device_get(evaluate.layouts(env, eps))
    side = np.asarray(lay.palette.sidewalk)
    rgb, paving = [], []
    for colours, on in ((lay.box_rgb, lay.box_on), (lay.round_rgb, lay.round_on)):
        on = np.asarray(on)
        rgb.append(np.asarray(colours)[on])
        paving.append(np.broadcast_to(side[:, None], np.asarray(colours).shape)[on])
    return np.concatenate(rgb), np.concatenate(paving)


def table(scenes: int = 200, luma_min: float = 0.0) -> str:
    """The Markdown table, one row per style set (and the floored wide styles)."""
    lines = [f"obstacle vs paving colour, the suite's obstacle-task layouts ({scenes} streets "
             f"per style set), every active obstacle", "",
             "| styles | obstacles | colour median | colour p10 | colour < 0.1 | luma median | "
             "luma < 0.05 |", "|---|---:|---:|---:|---:|---:|---:|"]
    rows = [(label, split, styles, 0.0) for label, split, styles in STYLES]
    if luma_min > 0:
        rows.append((f"train, wide, obstacle_luma_min={luma_min:g}", "train", "wide", luma_min))
    for label, split, styles, floor in rows:
        d, dl = contrast(*pairs(split, styles, scenes, floor))
        lines.append(f"| {label} | {len(d)} | {np.median(d):.3f} | {np.percentile(d, 10):.3f} "
                     f"| {(d < 0.1).mean():.3f} | {np.median(dl):.3f} | {(dl < 0.05).mean():.3f} |")
    return "\n".join(lines)


def run(cfg: ObstacleContrastConfig) -> str:
    if cfg.scenes < 1:
        raise ConfigError("scenes must be >= 1")
    if not 0.0 <= cfg.luma_min <= 0.5:
        raise ConfigError(f"luma_min: {cfg.luma_min} is not in [0, 0.5]")
    text = table(cfg.scenes, cfg.luma_min)
    return report(cfg, "contrast.md", text)


def main(argv=None) -> int:
    """``python -m experiments.obstacle_contrast [--preset P] [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
