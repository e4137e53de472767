"""``s2e export RUN --out policy.msgpack``: a single-file policy from a training checkpoint.

``format=stablehlo|onnx`` (``precision=fp32|fp16``) writes a deployable program instead:
``s2e_jax.artifact`` (RUN may then also be an exported ``policy.msgpack``).

``RUN`` is a pretraining run (a BC policy, ``S2EPolicy`` parameters) or a finetuning run (a
RAM + PPO policy, ``RLPolicy`` parameters). The file holds the parameters and anchors (flax
msgpack) and a JSON header: the model config, ``kind`` (``bc`` | ``rl``), the waypoint
``spacing`` the policy acts with, the step and the source run. ``load_exported`` returns
``(params, anchors, model_config)``; ``load_any`` also reads run folders and gives the header.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

DEFAULT_SPACING = 0.25      # the sim datasets' waypoint spacing (s2e collect)


@dataclasses.dataclass(frozen=True)
class ExportConfig:
    run: str = ""                  # a pretraining or finetuning run folder
    out: str = ""                  # default: <run>/policy.msgpack
    step: int | None = None        # default: the latest finalised checkpoint
    # msgpack (flax params, the default) | stablehlo (jax.export) | onnx (jax2onnx)
    format: str = "msgpack"
    precision: str = "fp32"        # stablehlo / onnx: fp32 | fp16 (weights stored in float16)
    inputs: str = ""               # stablehlo / onnx: recorded obs (.npz) for the parity check
    seed: int = 0                  # the parity check's random inputs
    platforms: tuple[str, ...] = ("cpu",)   # stablehlo: lowering platforms (cpu, cuda, ...)


def presets() -> dict[str, ExportConfig]:
    return {"default": ExportConfig()}


def restore_run(run: str | pathlib.Path, step: int | None = None) -> tuple[dict, dict]:
    """``({"params", "anchors"}, header)`` of a run's checkpoint (default: the latest)."""
    import jax

    from s2e_jax import config as config_lib
    from s2e_jax.checkpoint import Checkpointer, read_config

    ckpt_dir = pathlib.Path(run) / "checkpoints"
    raw = read_config(ckpt_dir, step)
    if "ppo" in raw:                                   # a finetuning run (s2e finetune)
        from s2e_jax import finetune

        fcfg = config_lib.from_dict(finetune.FinetuneConfig, raw)
        s = finetune.Setup(fcfg)
        target = jax.eval_shape(lambda: finetune.init_state(fcfg, s))
        with Checkpointer(ckpt_dir, async_save=False) as ck:
            restored = ck.restore({"train": target[0], "env": target[1]}, step)
        params, anchors, model = restored.state["train"].params, s.anchors, s.model_cfg
        header = {"kind": "rl", "spacing": fcfg.spacing, "mode": fcfg.mode,
                  "scratch": fcfg.scratch, "base_policy": fcfg.policy}
    else:                                              # a pretraining run (s2e pretrain)
        from s2e_jax import pretrain

        pcfg = config_lib.from_dict(pretrain.PretrainConfig, raw)
        anchors = pretrain.load_anchors(pcfg)
        # shapes only: a pretrained encoder's weights come from the checkpoint, not the file
        target = jax.eval_shape(lambda: pretrain.init_state(pcfg, anchors, encoder=None))
        with Checkpointer(ckpt_dir, async_save=False) as ck:
            restored = ck.restore(target, step)
        params, model = restored.state.params, pcfg.model
        header = {"kind": "bc", "spacing": DEFAULT_SPACING}
    header.update(model=config_lib.to_dict(model), step=restored.step, run=str(run))
    return {"params": jax.device_get(params), "anchors": np.asarray(anchors)}, header


def run(cfg: ExportConfig) -> pathlib.Path:
    from s2e_jax import config as config_lib
    from s2e_jax.checkpoint import export_policy

    if not cfg.run:
        raise config_lib.ConfigError("export needs RUN (a pretraining or finetuning run folder)")
    if cfg.format not in ("msgpack", "stablehlo", "onnx"):
        raise config_lib.ConfigError(f"format must be msgpack, stablehlo or onnx, got "
                                     f"{cfg.format!r}")
    if cfg.format != "msgpack":
        raise config_lib.ConfigError(f"format={cfg.format}: s2e_jax.artifact.export_run writes "
                                     f"deployable programs (`s2e export` calls it)")
    if cfg.precision != "fp32":
        raise config_lib.ConfigError("precision=fp16 applies to format=stablehlo|onnx; the "
                                     "msgpack export keeps the trained float32 weights")
    tree, header = restore_run(cfg.run, cfg.step)
    out = pathlib.Path(cfg.out or pathlib.Path(cfg.run) / "policy.msgpack")
    export_policy(out, tree, header)
    print(f"exported {header['kind']} policy, step {header['step']} -> {out}")
    return out


def load_any(path: str | pathlib.Path):
    """``(params, anchors, ModelConfig, header)`` from an exported file or a run folder."""
    from s2e_jax import config as config_lib
    from s2e_jax.checkpoint import CheckpointError, load_policy
    from s2e_jax.models.config import ModelConfig

    p = pathlib.Path(path)
    if p.is_dir() and (p / "checkpoints").is_dir():
        tree, header = restore_run(p)
    elif p.is_file() or (p.is_dir() and (p / "policy.msgpack").is_file()):
        tree, header = load_policy(p)
    else:
        raise CheckpointError(f"policy {path}: neither an exported policy file nor a run folder "
                              f"with checkpoints/")
    header = {"kind": "bc", "spacing": DEFAULT_SPACING, **header}
    try:
        model = config_lib.from_dict(ModelConfig, header["model"])
    except (KeyError, config_lib.ConfigError) as e:
        raise CheckpointError(f"policy {path}: bad model config in the header: {e}") from e
    return tree["params"], tree["anchors"], model, header


def load_exported(path: str | pathlib.Path):
    """``(params, anchors, ModelConfig)`` from an exported policy file."""
    params, anchors, model, _ = load_any(path)
    return params, anchors, model
