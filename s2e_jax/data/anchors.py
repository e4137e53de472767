"""K-means anchors over the unified dataset (the paper's intention points).

For every valid sample position (trajectory, t) the next ``horizon`` waypoints are taken in
the robot frame at t, normalised by the dataset's spacing (as the loader does), then divided
by their velocity scale (mean step norm, floored at ``losses.V_MIN``): the trajectory *shape*
in which the AGDM loss assigns modes and the model reads its anchors. K-means clusters the
shapes' end points into ``num_anchors`` intention points; for the plot (the paper's anchor
figure) each cluster also reports the mean first shape point (its start point).
Stored beside the shards as ``anchors-<K>.npz`` (end [K, 2], start [K, 2], count [K],
space "shape"); a file without ``space`` (waypoint space, before 2026-12-16) is refused.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import numpy as np

from s2e_jax.data.shards import ShardReader
from s2e_jax.losses import V_MIN

SPACE = "shape"     # waypoints / spacing / velocity scale, as losses.target_shape


@dataclasses.dataclass(frozen=True)
class AnchorConfig:
    sources: tuple[str, ...] = ("data/sim",)
    num_anchors: int = 64
    horizon: int = 10
    iters: int = 100
    seed: int = 0
    max_samples: int = 200_000       # random subsample for speed
    out: str = ""                    # default: <first source>/anchors-<K>.npz


def presets() -> dict[str, AnchorConfig]:
    return {"default": AnchorConfig()}


def normalised_waypoints(index: dict, horizon: int) -> np.ndarray:
    """Robot-frame next ``horizon`` waypoints / spacing for every valid sample -> [S, T, 2]."""
    out = []
    offsets, pos, yaw = index["offsets"], index["positions"], index["yaw"]
    for i in range(len(offsets) - 1):
        a, b = int(offsets[i]), int(offsets[i + 1])
        n = b - a
        if n <= horizon:
            continue
        t = np.arange(n - horizon)
        fut = t[:, None] + np.arange(1, horizon + 1)[None]
        p = pos[a:b].astype(np.float64)
        c, s = np.cos(yaw[a:b][t]), np.sin(yaw[a:b][t])
        d = p[fut] - p[t][:, None]
        local = np.stack([c[:, None] * d[..., 0] + s[:, None] * d[..., 1],
                          -s[:, None] * d[..., 0] + c[:, None] * d[..., 1]], -1)
        out.append(local / float(index["traj_spacing"][i]))
    if not out:
        raise ValueError(f"no trajectory longer than horizon={horizon}")
    return np.concatenate(out).astype(np.float32)


def trajectory_shapes(wps: np.ndarray) -> np.ndarray:
    """``[S, T, 2]`` normalised waypoints -> shapes ``w / max(v, V_MIN)`` with ``v`` the mean
    step norm (``w_0 = 0``), the loader's ``velocity_scale``."""
    steps = np.diff(np.concatenate([np.zeros_like(wps[:, :1]), wps], 1), axis=1)
    v = np.linalg.norm(steps, axis=-1).mean(-1)
    return wps / np.maximum(v, V_MIN)[:, None, None]


def kmeans(x: np.ndarray, k: int, iters: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Lloyd's K-means with k-means++ seeding -> (centres [k, D], labels [N])."""
    rng = np.random.default_rng(seed)
    if len(x) < k:
        raise ValueError(f"num_anchors={k} exceeds the {len(x)} samples")
    centres = [x[rng.integers(len(x))]]
    d2 = ((x - centres[0]) ** 2).sum(-1)
    for _ in range(1, k):
        p = d2 / d2.sum() if d2.sum() > 0 else np.full(len(x), 1 / len(x))
        centres.append(x[rng.choice(len(x), p=p)])
        d2 = np.minimum(d2, ((x - centres[-1]) ** 2).sum(-1))
    c = np.stack(centres)
    labels = np.zeros(len(x), np.int64)
    for _ in range(iters):
        labels = ((x[:, None] - c[None]) ** 2).sum(-1).argmin(1)
        new = np.stack([x[labels == j].mean(0) if (labels == j).any() else c[j]
                        for j in range(k)])
        if np.allclose(new, c):
            break
        c = new
    return c, labels


def compute(cfg: AnchorConfig) -> dict[str, np.ndarray]:
    wps = trajectory_shapes(np.concatenate(
        [normalised_waypoints(ShardReader(s).index, cfg.horizon) for s in cfg.sources]))
    rng = np.random.default_rng(cfg.seed)
    if len(wps) > cfg.max_samples:
        wps = wps[rng.choice(len(wps), cfg.max_samples, replace=False)]
    end, labels = kmeans(wps[:, -1], cfg.num_anchors, cfg.iters, cfg.seed)
    order = np.lexsort((end[:, 1], end[:, 0]))           # deterministic anchor order
    end = end[order]
    remap = np.argsort(order)
    labels = remap[labels]
    start = np.stack([wps[labels == j, 0].mean(0) if (labels == j).any() else np.zeros(2)
                      for j in range(cfg.num_anchors)])
    count = np.bincount(labels, minlength=cfg.num_anchors)
    return {"end": end.astype(np.float32), "start": start.astype(np.float32), "count": count,
            "space": np.array(SPACE)}


def plot(anchors: dict[str, np.ndarray], path: str | pathlib.Path, title: str = ""):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.scatter(anchors["end"][:, 1], anchors["end"][:, 0], marker="s", c="red", s=18,
               label="end points")
    ax.scatter(anchors["start"][:, 1], anchors["start"][:, 0], marker="o", c="green", s=12,
               label="start points")
    ax.set_xlabel("lateral (left +), shape units")
    ax.set_ylabel("forward, shape units")
    ax.invert_xaxis()
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title(title or f"{len(anchors['end'])} K-means anchors (robot frame)", fontsize=9)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def default_path(source: str | pathlib.Path, num_anchors: int) -> pathlib.Path:
    """Where ``s2e anchors`` (and pretraining) put the anchors of a data source."""
    return pathlib.Path(source) / f"anchors-{num_anchors}.npz"


def resolve(anchors: str, init: str, sources, num_anchors: int) -> tuple[str, str]:
    """Where a pretraining run's anchors come from: ``("init", policy)`` (a run that starts
    from a policy and names no anchors file keeps the policy's), else ``("file", path)``: the
    file named by ``anchors`` or the K-means file beside the first data source."""
    if init and not anchors:
        return "init", str(init)
    return "file", str(anchors or default_path(sources[0], num_anchors))


def load(path: str | pathlib.Path) -> dict[str, np.ndarray]:
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"anchors file not found: {path} (run `s2e anchors`)")
    with np.load(path) as z:
        out = {k: z[k] for k in z.files}
    if str(out.get("space", "")) != SPACE:
        raise ValueError(f"anchors file {path} holds waypoint-space anchors (no space={SPACE!r}); "
                         f"the loss reads anchors as trajectory shapes: delete it and rerun "
                         f"`s2e anchors` (pretraining recomputes a missing file)")
    return out


def run(cfg: AnchorConfig) -> pathlib.Path:
    anchors = compute(cfg)
    out = pathlib.Path(cfg.out or default_path(cfg.sources[0], cfg.num_anchors))
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as f:
        np.savez(f, **anchors)
    out.with_suffix(".json").write_text(json.dumps(
        {"sources": list(cfg.sources), "num_anchors": cfg.num_anchors,
         "horizon": cfg.horizon, "seed": cfg.seed, "space": SPACE}, indent=2))
    plot(anchors, out.with_suffix(".png"))
    print(f"anchors -> {out} (+ .png plot)")
    return out
