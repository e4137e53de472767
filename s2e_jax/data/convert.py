"""``s2e convert gnm|recon SRC --out DST``: real datasets to shards (see gnm.py, recon.py)."""

from __future__ import annotations

import dataclasses

from s2e_jax.config import ConfigError
from s2e_jax.data import shards
from s2e_jax.data.gnm import iter_gnm
from s2e_jax.data.recon import iter_recon
from s2e_jax.run import progress


@dataclasses.dataclass(frozen=True)
class ConvertConfig:
    src: str = ""
    out: str = ""
    dataset: str = "recon"             # GNM folders: the dataset's name in the spacing table
    rate_hz: float | None = None       # source rate; None: the table's value (RECON: required)
    table: str = ""                    # optional JSON extending the dataset table
    image_size: tuple[int, ...] = ()   # (h, w) to resize frames to; () keeps the source size
    max_reject_fraction: float = 0.2
    overwrite: bool = False
    frames_per_shard: int = 4096


def presets() -> dict[str, ConvertConfig]:
    return {"default": ConvertConfig()}


def _check(cfg: ConvertConfig) -> None:
    if not cfg.src or not cfg.out:
        raise ConfigError("convert needs SRC and --out DST")
    if cfg.image_size and len(cfg.image_size) != 2:
        raise ConfigError(f"image_size: expected (h, w), got {cfg.image_size}")


def _finish(cfg: ConvertConfig, it, kind: str) -> dict:
    manifest = shards.convert(it, cfg.out, max_reject_fraction=cfg.max_reject_fraction,
                              overwrite=cfg.overwrite, frames_per_shard=cfg.frames_per_shard,
                              progress=lambda x: progress(x, desc=f"convert {kind}"),
                              extra={"source": f"s2e convert {kind}", "src": cfg.src})
    print(f"{manifest['num_trajectories']} trajectories, {manifest['num_frames']} frames, "
          f"{manifest['num_rejected']} rejected -> {cfg.out}")
    return manifest


def run_gnm(cfg: ConvertConfig) -> dict:
    _check(cfg)
    it = iter_gnm(cfg.src, cfg.dataset, rate_hz=cfg.rate_hz, table_path=cfg.table or None,
                  image_size=tuple(cfg.image_size) or None)
    return _finish(cfg, it, "gnm")


def run_recon(cfg: ConvertConfig) -> dict:
    _check(cfg)
    if cfg.rate_hz is None:
        raise ConfigError("rate_hz: RECON stores no timestamps; give its rate (e.g. rate_hz=4)")
    it = iter_recon(cfg.src, rate_hz=cfg.rate_hz, image_size=tuple(cfg.image_size) or None)
    return _finish(cfg, it, "recon")
