"""``s2e collect``: expert demonstrations from the MJX sidewalk envs, written as shards.

Like the paper's offline data these are passive logs of competent driving along sidewalks
with the robot's own camera: the privileged expert drives, each 5 Hz step stores the camera
frame and the robot pose; episodes that ended in a collision or off the walkable area are
dropped (they are not competent driving), as are episodes shorter than ``min_steps``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from envs import expert, rollout
from envs.config import CameraConfig, EnvConfig, SceneConfig
from envs.sidewalk import SidewalkEnv
from s2e_jax import closed_loop
from s2e_jax.data import shards
from s2e_jax.data.record import Trajectory, wrap
from s2e_jax.restore import load_any
from s2e_jax.run import progress


@dataclasses.dataclass(frozen=True)
class CollectConfig:
    out: str = "data/sim"
    overwrite: bool = False
    tasks: tuple[str, ...] = ("empty", "obstacle", "pedestrian", "both")
    episodes_per_task: int = 64
    worlds: int = 32                 # episodes rolled out in parallel
    steps: int = 250
    min_steps: int = 20
    seed: int = 0
    robot: Literal["wheeled", "quadruped", "humanoid"] = "wheeled"
    # legged robots: "legged" walks them on simulated legs (the camera sees the gait)
    locomotion: Literal["ideal", "legged"] = "ideal"
    dataset: str = ""                # the dataset label in the records; "": sim_<robot>
    spacing: float = 0.25            # metric waypoint spacing (m); the expert drives <= 1.4 m/s
    split: Literal["train", "heldout"] = "train"
    # visual styles of the train split (envs.config.SceneConfig.train_styles)
    styles: Literal["narrow", "wide"] = "narrow"
    camera: CameraConfig = CameraConfig(height=64, width=64)
    frames_per_shard: int = 4096
    # drive with an exported policy instead of the expert (S2E-SFT: rollouts of the pretrained
    # policy); the camera then follows the policy's model
    policy: str = ""


def presets() -> dict[str, CollectConfig]:
    base = CollectConfig()
    return {"default": base,
            "tiny": dataclasses.replace(base, tasks=("empty",), episodes_per_task=2, worlds=2,
                                        steps=40, min_steps=10,
                                        camera=CameraConfig(height=32, width=32))}


def trajectories(cfg: CollectConfig, progress=None):
    """Yield ``Trajectory`` objects (or ``(name, reason)`` for dropped episodes)."""
    import jax

    driver = None if not cfg.policy else _policy_driver(cfg)
    for task_id, task in enumerate(cfg.tasks):
        if driver is None:
            env_cfg, controller = (EnvConfig(robot=cfg.robot, task=task, split=cfg.split,
                                             mode="train", camera=cfg.camera,
                                             locomotion=cfg.locomotion,
                                             scene=SceneConfig(train_styles=cfg.styles)),
                                   expert.CONTROLLERS["expert"])
        else:
            env_cfg, controller = driver(task)
        env = SidewalkEnv(env_cfg)
        fn = jax.jit(lambda k, env=env, c=controller: rollout.episodes(env, c, k, cfg.steps))
        n_batches = -(-cfg.episodes_per_task // cfg.worlds)
        batches = range(n_batches) if progress is None else progress(
            range(n_batches), desc=f"collect {task}")
        for b in batches:
            key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), task_id), b)
            _, traj, state = jax.device_get(fn(jax.random.split(key, cfg.worlds)))
            reason = np.asarray(state.info["terminal_reason"])
            for i in range(cfg.worlds):
                if b * cfg.worlds + i >= cfg.episodes_per_task:
                    break
                name = f"{task}/{b * cfg.worlds + i:05d}"
                done = traj["done"][:, i]
                n = int(np.argmax(done)) + 1 if done.any() else cfg.steps
                if reason[i] in (2, 3):
                    yield name, "collision" if reason[i] == 3 else "left the walkable area"
                    continue
                if n < cfg.min_steps:
                    yield name, f"too short ({n} steps)"
                    continue
                yield Trajectory(positions=np.asarray(traj["xy"][:n, i], np.float64),
                                 yaw=wrap(np.asarray(traj["yaw"][:n, i], np.float64)),
                                 timestamps=np.arange(n) * env.cfg.control_dt,
                                 frames=np.asarray(traj["frame"][:n, i]),
                                 dataset=cfg.dataset or f"sim_{cfg.robot}",
                                 spacing=cfg.spacing, name=name)


def _policy_driver(cfg: CollectConfig):
    """``task -> (env config, controller)`` of an exported policy (most likely trajectory)."""
    params, anchors, model, header = load_any(cfg.policy)

    def driver(task):
        env_cfg = closed_loop.env_for(model, task, cfg.split)
        scene = dataclasses.replace(env_cfg.scene, train_styles=cfg.styles)
        env_cfg = dataclasses.replace(env_cfg, robot=cfg.robot, mode="train", scene=scene,
                                      locomotion=cfg.locomotion)
        return env_cfg, closed_loop.controller(header["kind"], params, anchors, model, env_cfg,
                                               header["spacing"])

    return driver


def run(cfg: CollectConfig) -> dict:
    manifest = shards.convert(trajectories(cfg, progress), cfg.out, max_reject_fraction=1.0,
                              overwrite=cfg.overwrite, frames_per_shard=cfg.frames_per_shard,
                              extra={"source": "s2e collect", "tasks": list(cfg.tasks),
                                     "driver": cfg.policy or "expert", "robot": cfg.robot,
                                     "styles": cfg.styles})
    print(f"collected {manifest['num_trajectories']} trajectories, {manifest['num_frames']} "
          f"frames ({manifest['num_rejected']} episodes dropped) -> {cfg.out}")
    return manifest
