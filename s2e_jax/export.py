"""``s2e export RUN --out policy.msgpack``: a single-file policy from a training checkpoint.

``format=stablehlo|onnx`` (``precision=fp32|fp16``, ``cache=none|features``) writes a
deployable program instead:
``s2e_jax.artifact`` (RUN may then also be an exported ``policy.msgpack``).

``RUN`` is a pretraining run (a BC policy, ``S2EPolicy`` parameters) or a finetuning run (a
RAM + PPO policy, ``RLPolicy`` parameters). The file holds the parameters and anchors (flax
msgpack) and a JSON header: the model config, ``kind`` (``bc`` | ``rl``), the waypoint
``spacing`` the policy acts with, the step and the source run; ``s2e_jax.restore`` reads it
(and run folders) back.
"""

from __future__ import annotations

import dataclasses
import pathlib

from s2e_jax import config as config_lib
from s2e_jax.checkpoint import export_policy
from s2e_jax.restore import restore_run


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
    # stablehlo / onnx: none (the program takes the k+1 frames) | features (the current frame
    # and the past frames' pooled features [B, k, C]; the CNN runs on one frame a decision)
    cache: str = "none"


def presets() -> dict[str, ExportConfig]:
    return {"default": ExportConfig()}


def run(cfg: ExportConfig) -> pathlib.Path:
    if not cfg.run:
        raise config_lib.ConfigError("export needs RUN (a pretraining or finetuning run folder)")
    if cfg.format not in ("msgpack", "stablehlo", "onnx"):
        raise config_lib.ConfigError(f"format must be msgpack, stablehlo or onnx, got "
                                     f"{cfg.format!r}")
    if cfg.format != "msgpack":
        raise config_lib.ConfigError(f"format={cfg.format}: s2e_jax.artifact.export_run writes "
                                     f"deployable programs (`s2e export` calls it)")
    if cfg.cache != "none":
        raise config_lib.ConfigError(f"cache={cfg.cache}: applies to format=stablehlo|onnx")
    if cfg.precision != "fp32":
        raise config_lib.ConfigError("precision=fp16 applies to format=stablehlo|onnx; the "
                                     "msgpack export keeps the trained float32 weights")
    tree, header = restore_run(cfg.run, cfg.step)
    out = pathlib.Path(cfg.out or pathlib.Path(cfg.run) / "policy.msgpack")
    export_policy(out, tree, header)
    print(f"exported {header['kind']} policy, step {header['step']} -> {out}")
    return out
