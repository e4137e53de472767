"""How closely each robot follows a scripted path under its 5 Hz waypoint tracker (issue 18
item 6: RMS lateral error on 10 m paths).

    python -m experiments.path_tracking [robots=wheeled,quadruped,humanoid] \\
        [locomotion=ideal|legged] [locomotion_policy=FILE] [worlds=32] [length=10] \\
        [speed=0.6] [out=tracking.md]

The paths are the first ``length`` metres of the reference routes of ``worlds`` sidewalk
scenes (task ``empty``, held-out split: straight runs, kerb crossings with their turns).
Each 5 Hz step a pure path follower hands the env the next ``horizon`` points of the path
ahead of the robot's projection on it, ``speed * 0.2`` m apart, in the robot frame: the same
action the navigation policy emits, through the same PD tracker and, with
``locomotion=legged``, the same walking policy at 50 Hz. A world finishes when its
projection passes ``length - 0.3`` m or it arrives at the goal of a shorter route; the env
may end it first (leaving the walkable area, a fall). Reported per robot: RMS and 95th
percentile of the distance to the path over the steps before it finishes, the share of
worlds that finish, falls, off-walk ends, and the speed made good along the path (arc
length of the projection over time: a robot that cuts the inside of a turn makes good
more than ``speed``). The table goes to ``runs/path-tracking-<stamp>/tracking.md`` beside
its config.json and ``tracking.json`` (and to ``out``, if given).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import sys
from typing import Literal

import jax
import jax.numpy as jp
import numpy as np

import envs
from envs import scene as scene_lib
from envs.robots import ROBOTS
from envs.sidewalk import yaw_rotate
from s2e_jax import cli
from s2e_jax.config import ConfigError
from s2e_jax.run import Run


@dataclasses.dataclass(frozen=True)
class PathTrackingConfig:
    name: str = "path-tracking"
    out_dir: str = "runs"
    robots: tuple[str, ...] = ("wheeled", "quadruped", "humanoid")
    locomotion: Literal["ideal", "legged"] = "ideal"   # legged: the wheeled robot stays ideal
    locomotion_policy: str = ""     # legged: a walking policy file (default: the shipped one)
    worlds: int = 32
    length: float = 10.0            # metres of each route followed
    speed: float = 0.6              # m/s of the points handed to the tracker
    split: Literal["train", "heldout"] = "heldout"
    seed: int = 0
    out: str = ""                   # also write the table to this file


def presets() -> dict[str, PathTrackingConfig]:
    return {"default": PathTrackingConfig(),
            "tiny": PathTrackingConfig(robots=("wheeled",), worlds=2, length=1.5)}


COMMAND = cli.Command("experiments.path_tracking", __doc__.split("\n")[0],
                      "experiments.path_tracking:presets", "experiments.path_tracking:run")


def follower(path: jax.Array, xy: jax.Array, yaw: jax.Array, horizon: int, step: float):
    """The next ``horizon`` points of ``path`` ahead of the projection of ``xy``, ``step`` m
    apart, in the robot frame -> ``[horizon, 2]`` (the env's action)."""
    s0, _ = scene_lib.path_progress(path, xy)
    pts = scene_lib.path_point_at(path, s0 + step * (jp.arange(horizon) + 1.0))
    return yaw_rotate(pts - xy, -yaw)


def track(cfg: PathTrackingConfig, robot: str) -> dict[str, float]:
    """Follow the paths with ``robot`` -> its row of the table (metres, rates, m/s)."""
    locomotion = cfg.locomotion if robot != "wheeled" else "ideal"
    env = envs.make(f"sidewalk-{robot}", task="empty", mode="eval", split=cfg.split,
                    locomotion=locomotion, locomotion_policy=cfg.locomotion_policy)
    ecfg = env.cfg
    step_m = cfg.speed * ecfg.control_dt
    steps = int(math.ceil(cfg.length / cfg.speed / ecfg.control_dt * 1.5)) + 5

    def one(key):
        state = env.reset(key)
        path = state.info["layout"].path
        length = jp.minimum(cfg.length, state.info["layout"].path_len)

        def body(carry, _):
            st, active = carry
            xy, yaw = env.robot.pose(st.data.qpos)
            nxt = env.step(st, follower(path, xy, yaw, ecfg.horizon, step_m))
            xy1, _ = env.robot.pose(nxt.data.qpos)
            s1, lateral = scene_lib.path_progress(path, xy1)
            reason = nxt.info["terminal_reason"]
            ended = nxt.done > 0
            finished = (s1 >= length - 0.3) | (ended & (reason == 1))    # 1: arrived
            out = dict(lateral=lateral, active=active, s=s1,
                       fell=active & ended & (reason == 4),
                       offwalk=active & ended & (reason == 2),
                       finished=active & finished & ~(ended & (reason > 1)))
            return (nxt, active & ~finished & ~ended), out

        _, out = jax.lax.scan(body, (state, jp.ones((), bool)), None, length=steps)
        s0, _ = scene_lib.path_progress(path, env.robot.pose(state.data.qpos)[0])
        return out, length, s0

    out, length, s0 = jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(cfg.seed),
                                                          cfg.worlds))
    out = jax.device_get(out)
    act = np.asarray(out["active"], bool)                 # [W, T] before finishing
    lat = np.asarray(out["lateral"])[act]
    t_active = act.sum(1) * ecfg.control_dt               # seconds each world followed
    s_end = np.asarray(out["s"])[np.arange(cfg.worlds), np.maximum(act.sum(1) - 1, 0)]
    return {"robot": robot, "locomotion": locomotion, "worlds": cfg.worlds,
            "length_m": float(np.mean(np.asarray(length))),
            "rms_lateral_m": float(np.sqrt(np.mean(lat ** 2))),
            "p95_lateral_m": float(np.percentile(lat, 95)),
            "finished": float(np.asarray(out["finished"]).any(1).mean()),
            "fell": float(np.asarray(out["fell"]).any(1).mean()),
            "offwalk": float(np.asarray(out["offwalk"]).any(1).mean()),
            "speed_made_good": float(np.mean((s_end - np.asarray(s0))
                                             / np.maximum(t_active, 1e-9)))}


def table(rows: list[dict], cfg: PathTrackingConfig) -> str:
    lines = [f"path tracking: the first {cfg.length:g} m of {cfg.worlds} {cfg.split} routes "
             f"(task empty), points at {cfg.speed:g} m/s", "",
             "| robot | locomotion | RMS lateral (m) | p95 lateral (m) | finished | fell | "
             "off walk | speed made good (m/s) |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['robot']} | {r['locomotion']} | {r['rms_lateral_m']:.3f} | "
                     f"{r['p95_lateral_m']:.3f} | {r['finished']:.2f} | {r['fell']:.2f} | "
                     f"{r['offwalk']:.2f} | {r['speed_made_good']:.2f} |")
    return "\n".join(lines)


def run(cfg: PathTrackingConfig) -> list[dict]:
    for r in cfg.robots:
        if r not in ROBOTS:
            raise ConfigError(f"robots: unknown robot {r!r} ({', '.join(ROBOTS)})")
    if cfg.worlds < 1 or cfg.length <= 0 or cfg.speed <= 0:
        raise ConfigError("worlds, length and speed must be positive")
    with Run(cfg.out_dir, cfg.name, cfg, tensorboard=False) as run_:
        rows = [track(cfg, r) for r in cfg.robots]
        text = table(rows, cfg)
        run_.path("tracking.md").write_text(text + "\n")
        run_.path("tracking.json").write_text(json.dumps(rows, indent=1) + "\n")
    print(text)
    if cfg.out:
        pathlib.Path(cfg.out).write_text(text + "\n")
    return rows


def main(argv=None) -> int:
    """``python -m experiments.path_tracking [--preset P] [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
