"""``s2e collect``: expert demonstrations from the MJX sidewalk envs, written as shards.

Like the paper's offline data these are passive logs of competent driving along sidewalks
with the robot's own camera: the privileged expert drives, each 5 Hz step stores the camera
frame and the robot pose; episodes that ended in a collision or off the walkable area are
dropped (they are not competent driving), as are episodes shorter than ``min_steps``.

With ``lapse > 0`` the expert lapses now and then (``envs.expert.lapsing``): it drives a random
safe arc for a few steps and then recovers. The episode is cut into segments before every
lapse action, so a label (the next ``horizon`` poses of a segment) never holds a lapse, while
the states a lapse left the robot in start the next segment with the expert's recovery as
their label: the off-course states a policy reaches on its own, which clean driving never
shows (DART-style recovery data, without querying the expert off the logged path).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from envs import expert, rollout
from envs.config import CameraConfig, EnvConfig, SceneConfig
from envs.sidewalk import SidewalkEnv
from s2e_jax import closed_loop
from s2e_jax.config import ConfigError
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
    styles: Literal["narrow", "wide", "mixed"] = "narrow"
    camera: CameraConfig = CameraConfig(height=64, width=64)
    frames_per_shard: int = 4096
    # drive with an exported policy instead of the expert (S2E-SFT: rollouts of the pretrained
    # policy); the camera then follows the policy's model
    policy: str = ""
    # per-step probability that the expert starts a lapse of `lapse_steps` steps (0: none)
    lapse: float = 0.0
    lapse_steps: int = 3


def validate(cfg: CollectConfig) -> None:
    """Refuse bad values by name before anything is compiled."""
    if not 0.0 <= cfg.lapse < 1.0:
        raise ConfigError(f"lapse={cfg.lapse} must be in [0, 1)")
    if cfg.lapse_steps < 1:
        raise ConfigError(f"lapse_steps={cfg.lapse_steps} must be >= 1")
    if cfg.lapse > 0 and cfg.policy:
        raise ConfigError("lapse is for the expert; it cannot be set with policy=")


def presets() -> dict[str, CollectConfig]:
    base = CollectConfig()
    return {"default": base,
            "tiny": dataclasses.replace(base, tasks=("empty",), episodes_per_task=2, worlds=2,
                                        steps=40, min_steps=10,
                                        camera=CameraConfig(height=32, width=32))}


def trajectories(cfg: CollectConfig, progress=None):
    """Yield ``Trajectory`` objects (or ``(name, reason)`` for dropped episodes) of a
    ``validate``d config."""
    import jax

    driver = None if not cfg.policy else _policy_driver(cfg)
    for task_id, task in enumerate(cfg.tasks):
        if driver is None:
            env_cfg, controller = (EnvConfig(robot=cfg.robot, task=task, split=cfg.split,
                                             mode="train", camera=cfg.camera,
                                             locomotion=cfg.locomotion,
                                             scene=SceneConfig(train_styles=cfg.styles)),
                                   expert.lapsing(cfg.lapse, cfg.lapse_steps) if cfg.lapse > 0
                                   else expert.CONTROLLERS["expert"])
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
                lapse = traj["lapse"][:n, i] if "lapse" in traj else np.zeros(n, bool)
                cuts = segments(lapse)
                for k, (a, z) in enumerate(cuts):
                    part = name if len(cuts) == 1 else f"{name}.{k}"
                    if z - a < cfg.min_steps:      # inside or between close lapses
                        continue
                    yield Trajectory(positions=np.asarray(traj["xy"][a:z, i], np.float64),
                                     yaw=wrap(np.asarray(traj["yaw"][a:z, i], np.float64)),
                                     timestamps=np.arange(a, z) * env.cfg.control_dt,
                                     frames=np.asarray(traj["frame"][a:z, i]),
                                     dataset=cfg.dataset or f"sim_{cfg.robot}",
                                     spacing=cfg.spacing, name=part)


def segments(lapse: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` index ranges of an episode cut before every lapse action.

    ``lapse [T]``: whether the action that led to pose ``t`` was a lapse. A segment ends at the
    pose before a lapse action and the next one starts at the pose that action led to, so no
    segment's future poses hold a lapse; single-pose segments inside a lapse are kept here
    and dropped, with every segment shorter than ``min_steps``, by the caller.
    """
    starts = [0] + [int(j) for j in np.flatnonzero(np.asarray(lapse, bool)) if j > 0]
    ends = starts[1:] + [len(lapse)]
    return list(zip(starts, ends, strict=True))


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
    validate(cfg)
    manifest = shards.convert(trajectories(cfg, progress), cfg.out, max_reject_fraction=1.0,
                              overwrite=cfg.overwrite, frames_per_shard=cfg.frames_per_shard,
                              extra={"source": "s2e collect", "tasks": list(cfg.tasks),
                                     "driver": cfg.policy or "expert", "robot": cfg.robot,
                                     "styles": cfg.styles, "lapse": cfg.lapse,
                                     "lapse_steps": cfg.lapse_steps})
    print(f"collected {manifest['num_trajectories']} trajectories, {manifest['num_frames']} "
          f"frames ({manifest['num_rejected']} episodes dropped) -> {cfg.out}")
    return manifest
