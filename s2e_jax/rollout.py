"""``s2e rollout``: episodes of a built-in controller in the sidewalk envs, metrics, plots
and a video (the episodes themselves: ``envs/rollout.py``)."""

from __future__ import annotations

import dataclasses
import json
from typing import Literal

import jax
import numpy as np

from envs import expert, viz
from envs.config import EnvConfig
from envs.rollout import episodes, summarize
from envs.sidewalk import SidewalkEnv
from s2e_jax.run import Run


@dataclasses.dataclass(frozen=True)
class RolloutConfig:
    name: str = "rollout"
    out_dir: str = "runs"
    env: EnvConfig = EnvConfig(mode="eval")
    controller: Literal["expert", "straight", "random"] = "expert"
    worlds: int = 8
    steps: int = 250                 # episode limit in navigation steps (5 Hz), 50 s
    seed: int = 0
    videos: int = 1
    plots: int = 4


def presets() -> dict[str, RolloutConfig]:
    base = RolloutConfig()
    small_cam = dataclasses.replace(base.env.camera, height=48, width=48)
    return {"default": base,
            "tiny": dataclasses.replace(base, worlds=2, steps=20, videos=1, plots=1,
                                        env=dataclasses.replace(base.env, camera=small_cam))}


def run(cfg: RolloutConfig) -> dict[str, float]:
    """``s2e rollout``: episodes of a built-in controller, metrics, plots and a video."""
    env = SidewalkEnv(cfg.env)
    ctrl = expert.CONTROLLERS[cfg.controller]
    keys = jax.random.split(jax.random.PRNGKey(cfg.seed), cfg.worlds)
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        fn = jax.jit(lambda k: episodes(env, ctrl, k, cfg.steps))
        metrics, traj, state = jax.device_get(fn(keys))
        summary = summarize(metrics)
        run_.log(0, {f"eval/{k}": v for k, v in summary.items()})
        with open(run_.path("episodes.jsonl"), "w") as f:
            for i in range(cfg.worlds):
                f.write(json.dumps({k: float(v[i]) for k, v in metrics.items()}) + "\n")
        for i in range(min(cfg.plots, cfg.worlds)):
            lay = jax.tree.map(lambda a, i=i: a[i], state.info["layout"])
            n = int(np.argmax(traj["done"][:, i])) + 1 if traj["done"][:, i].any() else cfg.steps
            viz.topdown_png(run_.path(f"topdown_{i}.png"), lay, traj["xy"][:n, i],
                            traj["ped"][:n, i], title=f"{cfg.controller} / {cfg.env.task} / "
                            f"world {i}: success={metrics['success'][i]:.0f}")
        for i in range(min(cfg.videos, cfg.worlds)):
            lay = jax.tree.map(lambda a, i=i: a[i], state.info["layout"])
            viz.rollout_video(run_.path(f"rollout_{i}.mp4"), lay, traj["frame"][:, i],
                              traj["xy"][:, i], traj["yaw"][:, i], traj["ped"][:, i])
        print(json.dumps({"run": str(run_.dir), **{k: round(v, 3) for k, v in summary.items()
                                                   if not k.endswith("ci95")}}))
    return summary
