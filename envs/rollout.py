"""Batched closed-loop episodes of a controller, plus the ``s2e rollout`` command.

``episodes`` runs every world until it terminates or times out (finished worlds are frozen),
as one jitted ``lax.scan``, and returns per-episode metrics (success, route completion,
collisions, SPL) and the trajectories for plots and videos.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Literal

import jax
import jax.numpy as jp
import numpy as np

from envs.config import EnvConfig

METRICS = ("success", "route_completion", "collisions", "spl")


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


def episodes(env, controller, keys: jax.Array, steps: int, record: bool = True):
    """Run one episode per key with an ``envs.expert.Controller``.

    Returns ``(metrics {name: [B]}, traj {name: [T, B, ...]}, final state)``.
    """
    return episodes_from(env, controller, jax.vmap(env.reset)(keys), steps, record)


def episodes_from(env, controller, state, steps: int, record: bool = True):
    """``episodes`` from given initial states ``[B]`` (e.g. ``env.reset_to`` per world)."""
    plan = jax.vmap(lambda st: controller.init(env, st))(state)

    def body(carry, _):
        s, finished, plan = carry
        action = jax.vmap(lambda st, p: controller.act(env, st, p))(s, plan)
        if controller.carries:
            action, nxt_plan = action
        nxt = jax.vmap(env.step)(s, action)

        def keep(a, b):
            f = finished.reshape(finished.shape + (1,) * (a.ndim - 1))
            return jp.where(f, a, b)

        s = jax.tree.map(keep, s, nxt)
        if controller.carries:
            plan = jax.tree.map(keep, plan, nxt_plan)
        finished = finished | (nxt.done > 0)
        xy, yaw = jax.vmap(env.robot.pose)(s.data.qpos)
        out = dict(xy=xy, yaw=yaw, ped=s.info["ped_pos"], done=finished)
        if record:
            out["frame"] = s.obs["frames"][:, -1]
        return (s, finished, plan), out

    finished = jp.zeros(state.done.shape[0], bool)
    (state, _, _), traj = jax.lax.scan(body, (state, finished, plan), None, length=steps)
    m = {k: state.metrics[f"episode/{k}"] for k in METRICS}
    m["arrived"] = (state.info["terminal_reason"] == 1).astype(jp.float32)
    m["offwalk"] = (state.info["terminal_reason"] == 2).astype(jp.float32)
    return m, traj, state


def summarize(metrics: dict[str, np.ndarray]) -> dict[str, float]:
    """Mean and 95% normal interval of each per-episode metric."""
    out = {}
    for k, v in metrics.items():
        v = np.asarray(v, np.float64)
        out[k] = float(v.mean())
        out[f"{k}_ci95"] = float(1.96 * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
    return out


def run(cfg: RolloutConfig) -> dict[str, float]:
    """``s2e rollout``: episodes of a built-in controller, metrics, plots and a video."""
    from envs import expert, viz
    from envs.sidewalk import SidewalkEnv
    from s2e_jax.run import Run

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
