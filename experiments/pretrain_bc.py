"""S2E-BC pretraining (AGDM) on simulator demonstrations, plus the BC-Single / Discrete variants.

Launch on the GPU machine (small model, 64x64 frames, 16 anchors)::

    python3 -m s2e_jax.cli collect out=data/sim episodes_per_task=512 worlds=512
    python3 -m experiments.pretrain_bc mode=gpu
    python3 -m experiments.pretrain_bc mode=gpu variant=discrete

Local mode (minutes on a CPU: tiny data, tiny model)::

    python3 -m experiments.pretrain_bc mode=local

Outputs: ``runs/pretrain-bc-<stamp>/`` (this config.json) holding the pretraining run.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Literal

from s2e_jax import cli, pretrain
from s2e_jax.data import collect
from s2e_jax.data.loader import LoaderConfig
from s2e_jax.models.config import named
from s2e_jax.run import Run

VARIANTS = {"bc": "small", "single": "bc-single", "discrete": "discrete"}


@dataclasses.dataclass(frozen=True)
class PretrainBCConfig:
    name: str = "pretrain-bc"
    out_dir: str = "runs"
    mode: Literal["local", "gpu"] = "local"
    variant: Literal["bc", "single", "discrete"] = "bc"
    data: str = ""                  # shard folder (default: data/sim[-local])


def presets() -> dict[str, PretrainBCConfig]:
    return {"default": PretrainBCConfig(), "gpu": PretrainBCConfig(mode="gpu")}


COMMAND = cli.Command("experiments.pretrain_bc", __doc__.split("\n")[0],
                      "experiments.pretrain_bc:presets", "experiments.pretrain_bc:run")


def config(mode: str, variant: str, data: str) -> pretrain.PretrainConfig:
    cfg = pretrain.presets()[VARIANTS[variant]]
    if mode == "local":
        model = dataclasses.replace(named("tiny"), image_size=32, cnn_widths=(8, 16))
        if variant == "single":
            model = dataclasses.replace(model, variant="single", num_anchors=1)
        elif variant == "discrete":
            model = dataclasses.replace(model, variant="discrete")
        cfg = dataclasses.replace(
            cfg, model=model, data=LoaderConfig(sources=(data,), batch_size=16, threads=4,
                                                goal_max=cfg.data.goal_max),
            steps=200, warmup=20, log_every=20, eval_every=100, eval_batches=4,
            checkpoint_every=100, lr=1e-3)
    return dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, sources=(data,)))


def data_folder(mode: str, data: str) -> str:
    """``data``, or the default shard folder of ``mode`` (collected here in local mode)."""
    data = data or ("data/sim-local" if mode == "local" else "data/sim")
    if mode == "local" and not (pathlib.Path(data) / "MANIFEST.json").exists():
        collect.run(dataclasses.replace(collect.presets()["tiny"], out=data, steps=120,
                                        episodes_per_task=8, worlds=8, tasks=("empty", "both"),
                                        camera=dataclasses.replace(
                                            collect.CollectConfig().camera, height=32,
                                            width=32, history=2)))
    return data


def run(cfg: PretrainBCConfig) -> dict:
    data = data_folder(cfg.mode, cfg.data)
    with Run(cfg.out_dir, cfg.name, cfg, tensorboard=False) as run_:
        pcfg = dataclasses.replace(config(cfg.mode, cfg.variant, data), out_dir=str(run_.dir))
        return pretrain.run(pcfg).metrics


def main(argv=None) -> int:
    """``python -m experiments.pretrain_bc [mode=local|gpu] [variant=...] [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
