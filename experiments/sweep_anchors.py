"""Anchor-count ablation (paper appendix table: 1 / 4 / 8 / 16 / 64 anchors, minADE and mAP).

Launch on the GPU machine (after `s2e collect out=data/sim ...`)::

    python3 -m s2e_jax.cli sweep anchors base.data.sources=data/sim base.steps=20000

Local mode (a CPU, minutes)::

    python3 -m experiments.sweep_anchors mode=local

Outputs: ``runs/sweep-anchors-<stamp>/`` (this config.json) holding the sweep's run folder.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Literal

from experiments.pretrain_bc import config as pretrain_config
from s2e_jax import cli, sweep
from s2e_jax.run import Run


@dataclasses.dataclass(frozen=True)
class SweepAnchorsConfig:
    name: str = "sweep-anchors"
    out_dir: str = "runs"
    mode: Literal["local", "gpu"] = "local"
    data: str = ""                  # shard folder (default: data/sim[-local])


def presets() -> dict[str, SweepAnchorsConfig]:
    return {"default": SweepAnchorsConfig(), "gpu": SweepAnchorsConfig(mode="gpu")}


COMMAND = cli.Command("experiments.sweep_anchors", __doc__.split("\n")[0],
                      "experiments.sweep_anchors:presets", "experiments.sweep_anchors:run")


def run(cfg: SweepAnchorsConfig) -> list[dict]:
    data = cfg.data or ("data/sim-local" if cfg.mode == "local" else "data/sim")
    base = pretrain_config(cfg.mode, "bc", data)
    counts = (1, 2, 4, 8) if cfg.mode == "local" else (1, 4, 8, 16, 64)
    with Run(cfg.out_dir, cfg.name, cfg, tensorboard=False) as run_:
        return sweep.run(dataclasses.replace(sweep.SweepConfig(), base=base, counts=counts,
                                             out_dir=str(run_.dir)))


def main(argv=None) -> int:
    """``python -m experiments.sweep_anchors [mode=local|gpu] [data=DIR] [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
