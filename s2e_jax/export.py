"""``s2e export RUN --out policy.msgpack``: a single-file policy from a training checkpoint.

The file holds the inference parameters and anchors (flax msgpack) and the JSON model config;
``load_exported`` returns ``(params, anchors, model_config)`` ready for ``S2EPolicy.apply``.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np


@dataclasses.dataclass(frozen=True)
class ExportConfig:
    run: str = ""                  # a pretraining run folder
    out: str = ""                  # default: <run>/policy.msgpack
    step: int | None = None        # default: the latest finalised checkpoint


def presets() -> dict[str, ExportConfig]:
    return {"default": ExportConfig()}


def run(cfg: ExportConfig) -> pathlib.Path:
    import jax

    from s2e_jax import config as config_lib
    from s2e_jax import pretrain
    from s2e_jax.checkpoint import Checkpointer, export_policy, read_config

    if not cfg.run:
        raise config_lib.ConfigError("export needs RUN (a pretraining run folder)")
    ckpt_dir = pathlib.Path(cfg.run) / "checkpoints"
    pcfg = config_lib.from_dict(pretrain.PretrainConfig, read_config(ckpt_dir, cfg.step))
    anchors = pretrain.load_anchors(pcfg)
    target = jax.eval_shape(lambda: pretrain.init_state(pcfg, anchors))
    with Checkpointer(ckpt_dir, async_save=False) as ck:
        restored = ck.restore(target, cfg.step)
    out = pathlib.Path(cfg.out or pathlib.Path(cfg.run) / "policy.msgpack")
    params = {"params": jax.device_get(restored.state.params), "anchors": np.asarray(anchors)}
    meta = {"model": config_lib.to_dict(pcfg.model), "step": restored.step,
            "run": str(cfg.run)}
    export_policy(out, params, meta)
    print(f"exported step {restored.step} -> {out}")
    return out


def load_exported(path: str | pathlib.Path):
    """``(params, anchors, ModelConfig)`` from an exported policy file."""
    from s2e_jax import config as config_lib
    from s2e_jax.checkpoint import load_policy
    from s2e_jax.models.config import ModelConfig

    tree, meta = load_policy(path)
    return tree["params"], tree["anchors"], config_lib.from_dict(ModelConfig, meta["model"])
