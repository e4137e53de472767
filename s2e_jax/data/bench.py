"""``s2e bench data``: loader throughput (samples/s) on this machine's CPUs.

With no ``loader.sources`` it first writes a synthetic shard folder (textured random frames
at ``image_size``, 5 Hz trajectories) into the run folder, so anyone can run it.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from s2e_jax.data import shards
from s2e_jax.data.loader import LoaderConfig, benchmark
from s2e_jax.data.record import Trajectory
from s2e_jax.run import Run


@dataclasses.dataclass(frozen=True)
class BenchDataConfig:
    name: str = "bench-data"
    out_dir: str = "runs"
    loader: LoaderConfig = LoaderConfig(batch_size=64, threads=16)
    image_size: int = 64               # synthetic frames: image_size x image_size
    trajectories: int = 40
    steps: int = 100
    batches: int = 20
    workers: tuple[int, ...] = (0, 2)  # grain worker processes to compare
    modes: tuple[str, ...] = ("decode", "index")   # loader.frames settings to compare


def presets() -> dict[str, BenchDataConfig]:
    base = BenchDataConfig()
    return {"default": base, "paper": dataclasses.replace(base, image_size=256),
            "tiny": dataclasses.replace(base, trajectories=4, steps=30, batches=3,
                                        workers=(0,), loader=LoaderConfig(batch_size=8))}


def synthetic(dst: str, n: int, steps: int, size: int, seed: int = 0) -> str:
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)

    def traj(i):
        yaw = np.cumsum(rng.normal(0, 0.05, steps))
        step = 0.25 * np.stack([np.cos(yaw), np.sin(yaw)], -1)
        frames = np.stack([np.roll(base, 3 * k + i, axis=1) for k in range(steps)])
        return Trajectory(positions=np.cumsum(step, 0), yaw=(yaw + np.pi) % (2 * np.pi) - np.pi,
                          timestamps=np.arange(steps) * 0.2, frames=frames,
                          dataset="synthetic", spacing=0.25, name=f"syn{i}")

    shards.convert((traj(i) for i in range(n)), dst, overwrite=True)
    return dst


def run(cfg: BenchDataConfig) -> list[dict]:
    rows = []
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        loader = cfg.loader
        if not loader.sources:
            src = synthetic(str(run_.path("synthetic")), cfg.trajectories, cfg.steps,
                            cfg.image_size)
            loader = dataclasses.replace(loader, sources=(src,))
        for i, (mode, w) in enumerate((m, w) for m in cfg.modes for w in cfg.workers):
            row = benchmark(dataclasses.replace(loader, workers=w, frames=mode), cfg.batches)
            row.update(cpus=os.cpu_count(), image_size=cfg.image_size, frames=mode)
            rows.append(row)
            run_.log(i, {f"bench/{k}": v for k, v in row.items() if k != "frames"})
            print(json.dumps(row), flush=True)
        run_.path("bench_data.json").write_text(json.dumps(rows, indent=2))
    return rows

