"""Read a trained policy back: an exported ``policy.msgpack`` or a run folder -> parameters,
anchors, model config and header.

No job module is imported and no environment is built: a run folder's checkpoint is read in the
shapes it was saved with (``Checkpointer.restore_saved``), and the config saved beside it says
which job wrote it (``ppo`` in it: ``s2e finetune``, else ``s2e pretrain``). The jobs read their
start policy through here, so the layer stays below them.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from s2e_jax import config as config_lib
from s2e_jax.checkpoint import Checkpointer, CheckpointError, load_policy
from s2e_jax.data import anchors as anchors_lib
from s2e_jax.models.config import ModelConfig

DEFAULT_SPACING = 0.25      # the sim datasets' waypoint spacing (s2e collect)
ANCHORS_FILE = "anchors.npy"  # a pretraining run's anchors [M, 2], beside its config.json


def default_anchors(m: int, horizon: int) -> np.ndarray:
    """A forward fan of ``m`` end points ``[m, 2]`` (training from scratch without data)."""
    ang = np.linspace(-1.0, 1.0, m) if m > 1 else np.zeros(1)
    return (horizon * np.stack([np.cos(ang), np.sin(ang)], -1)).astype(np.float32)


def _field(raw: dict, key: str, run):
    try:
        return raw[key]
    except KeyError:
        raise CheckpointError(f"run {run}: its saved config has no {key!r}") from None


def _model(raw: dict, run) -> ModelConfig:
    try:
        return config_lib.from_dict(ModelConfig, _field(raw, "model", run))
    except config_lib.ConfigError as e:
        raise CheckpointError(f"run {run}: bad model config: {e}") from e


def _pretrain_anchors(run: pathlib.Path, raw: dict, model: ModelConfig) -> np.ndarray:
    """The run's ``anchors.npy``; a run written before it existed: the file its config named
    (``anchors``), its ``init`` policy's, or the K-means file beside its first data source."""
    if (run / ANCHORS_FILE).is_file():
        return np.load(run / ANCHORS_FILE)
    where, path = anchors_lib.resolve(raw.get("anchors"), raw.get("init"),
                                      _field(raw, "data", run)["sources"], model.num_anchors)
    if where == "init":
        return np.asarray(load_any(path)[1])
    try:
        return anchors_lib.load(path)["end"]
    except (FileNotFoundError, ValueError) as e:
        raise CheckpointError(f"run {run}: its anchors: {e}") from None


def restore_run(run: str | pathlib.Path, step: int | None = None) -> tuple[dict, dict]:
    """``({"params", "anchors"}, header)`` of a run's checkpoint (default: the latest)."""
    run = pathlib.Path(run)
    with Checkpointer(run / "checkpoints", async_save=False) as ck:
        saved = ck.restore_saved(step)
    raw = saved.config
    if "ppo" in raw:                                   # a finetuning run (s2e finetune)
        params = saved.state["train"]["params"]
        if raw.get("scratch"):
            model = _model(raw, run)
            anchors = default_anchors(model.num_anchors, model.horizon)
        else:
            _, anchors, model, _ = load_any(_field(raw, "policy", run))
        if raw.get("dtype", "policy") != "policy":
            model = dataclasses.replace(model, dtype=raw["dtype"])
        header = {"kind": "rl", "spacing": _field(raw, "spacing", run),
                  "mode": _field(raw, "mode", run), "scratch": bool(raw.get("scratch")),
                  "base_policy": raw.get("policy", "")}
    else:                                              # a pretraining run (s2e pretrain)
        params, model = saved.state["params"], _model(raw, run)
        anchors = _pretrain_anchors(run, raw, model)
        header = {"kind": "bc", "spacing": DEFAULT_SPACING}
    header.update(model=config_lib.to_dict(model), step=saved.step, run=str(run))
    return {"params": params, "anchors": np.asarray(anchors, np.float32)}, header


def load_any(path: str | pathlib.Path):
    """A trained policy from an exported file or a run folder.

    Args:
        path: a ``policy.msgpack`` (or a folder holding one), or a pretraining / finetuning
            run folder with ``checkpoints/`` (its latest step).

    Returns:
        ``(params, anchors [M, 2], ModelConfig, header)``; the header's ``kind`` is ``bc`` or
        ``rl``, ``spacing`` the waypoint spacing in metres the policy acts with.

    Raises:
        CheckpointError: naming the file when it is missing, corrupt or of another format.
    """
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
