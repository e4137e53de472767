"""``s2e data inspect SRC``: trajectories, frames, hours, per-dataset stats and rejects."""

from __future__ import annotations

import collections
import dataclasses
import json
import pathlib

import numpy as np

from s2e_jax.config import ConfigError
from s2e_jax.data.shards import ShardReader


@dataclasses.dataclass(frozen=True)
class InspectConfig:
    src: str = ""
    verify: bool = True              # check every file's sha256 against the manifest


def presets() -> dict[str, InspectConfig]:
    return {"default": InspectConfig()}


def stats(src: str, verify: bool = True) -> dict:
    r = ShardReader(src, verify=verify)
    idx = r.index
    per: dict[str, dict] = {}
    for i in range(r.num_trajectories):
        a, b = int(r.offsets[i]), int(r.offsets[i + 1])
        p = idx["positions"][a:b]
        d = per.setdefault(r.dataset_of(i), {"trajectories": 0, "frames": 0, "seconds": 0.0,
                                             "metres": 0.0})
        d["trajectories"] += 1
        d["frames"] += b - a
        d["seconds"] += float(idx["timestamps"][b - 1] - idx["timestamps"][a])
        d["metres"] += float(np.linalg.norm(np.diff(p, axis=0), axis=-1).sum())
    for d in per.values():
        d["hours"] = d["seconds"] / 3600
        d["mean_speed"] = d["metres"] / max(d["seconds"], 1e-9)
    rejects = [json.loads(line) for line in
               (pathlib.Path(src) / "rejects.jsonl").read_text().splitlines() if line.strip()]
    reasons = collections.Counter(x["reason"] for x in rejects)
    return {"src": str(src), "trajectories": r.num_trajectories, "frames": r.num_frames,
            "hours": sum(d["hours"] for d in per.values()),
            "image_size": r.manifest["image_size"], "rate_hz": r.manifest["rate_hz"],
            "datasets": per, "rejected": len(rejects), "reject_reasons": dict(reasons)}


def run(cfg: InspectConfig) -> dict:
    if not cfg.src:
        raise ConfigError("data inspect needs SRC (a shard folder)")
    s = stats(cfg.src, cfg.verify)
    print(f"{s['src']}: {s['trajectories']} trajectories, {s['frames']} frames, "
          f"{s['hours']:.3f} h at {s['rate_hz']} Hz, frames {s['image_size']}")
    for name, d in s["datasets"].items():
        print(f"  {name:<14} {d['trajectories']:>6} traj {d['frames']:>8} frames "
              f"{d['hours']:8.3f} h  {d['mean_speed']:.2f} m/s")
    print(f"  rejected: {s['rejected']}" + "".join(f"\n    {n} x {r}" for r, n in
                                                  s["reject_reasons"].items()))
    return s
