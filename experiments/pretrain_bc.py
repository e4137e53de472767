"""S2E-BC pretraining (AGDM) on simulator demonstrations, plus the BC-Single / Discrete variants.

Launch on the GPU machine (small model, 64x64 frames, 16 anchors)::

    python3 -m s2e_jax.cli collect out=data/sim episodes_per_task=512 worlds=512
    python3 -m experiments.pretrain_bc --mode gpu
    python3 -m experiments.pretrain_bc --mode gpu --variant discrete

Local mode (minutes on a CPU: tiny data, tiny model)::

    python3 -m experiments.pretrain_bc --mode local
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib

from s2e_jax import pretrain
from s2e_jax.data import collect
from s2e_jax.data.loader import LoaderConfig
from s2e_jax.models.config import named

VARIANTS = {"bc": "small", "single": "bc-single", "discrete": "discrete"}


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


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mode", choices=("local", "gpu"), default="local")
    p.add_argument("--variant", choices=tuple(VARIANTS), default="bc")
    p.add_argument("--data", default=None, help="shard folder (default: data/sim[-local])")
    a = p.parse_args(argv)
    data = a.data or ("data/sim-local" if a.mode == "local" else "data/sim")
    if a.mode == "local" and not (pathlib.Path(data) / "MANIFEST.json").exists():
        collect.run(dataclasses.replace(collect.presets()["tiny"], out=data, steps=120,
                                        episodes_per_task=8, worlds=8, tasks=("empty", "both"),
                                        camera=dataclasses.replace(
                                            collect.CollectConfig().camera, height=32,
                                            width=32, history=2)))
    return pretrain.run(config(a.mode, a.variant, data)).metrics


if __name__ == "__main__":
    main()
