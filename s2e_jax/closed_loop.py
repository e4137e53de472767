"""A policy in the closed loop: an exported BC or RL policy as an ``envs`` controller.

Used by NavBench-MJX (``s2e_jax/evaluate.py``), the demo and ``s2e collect policy=...``.
"""

from __future__ import annotations

import dataclasses

from envs.config import EnvConfig
from s2e_jax.models import inference


def eval_env(image_size: int = 64, history: int = 10, horizon: int = 10, *,
             robot: str = "wheeled", task: str = "both", split: str = "heldout",
             locomotion: str = "ideal", pedestrians: str = "scripted",
             route_goals: bool = False, train_styles: str = "narrow") -> EnvConfig:
    """An eval-mode env with the given camera and action horizon (waypoints per action);
    ``locomotion="legged"``: legged robots walk on simulated legs; ``pedestrians``: the
    scene's pedestrian model (``scripted`` or ``reactive``); ``route_goals``: the policy
    sees the route's next waypoint (``EnvConfig.route_goals``); ``train_styles``: which
    train styles ``split="train"`` draws (``SceneConfig.train_styles``)."""
    cam = dataclasses.replace(EnvConfig().camera, height=image_size, width=image_size,
                              history=history)
    scene = dataclasses.replace(EnvConfig().scene, pedestrians=pedestrians,
                                train_styles=train_styles)
    return EnvConfig(robot=robot, task=task, split=split, mode="eval", camera=cam,
                     horizon=horizon, locomotion=locomotion, scene=scene,
                     route_goals=route_goals)


def env_for(model_cfg, task: str, split: str = "heldout") -> EnvConfig:
    """An eval-mode env whose camera and horizon match the model's frames and context."""
    return eval_env(model_cfg.image_size, model_cfg.context, model_cfg.horizon, task=task,
                    split=split)


def controller(kind: str, params, anchors, model_cfg, env_cfg: EnvConfig, spacing: float,
               goal: str = "both", sample: bool = False, cache: bool = True,
               modes: str = "policy", speed: float = 1.0):
    """The controller of an exported policy of ``kind`` ``bc`` or ``rl`` (``load_any``; an
    RL draw uses its finetuned std head). ``sample``: act with a draw from the mixture (as
    RL does) instead of the most likely trajectory; the draw's key is the episode's rng
    folded with the step. ``cache``: carry the past frames' features from step to step
    (the CNN sees one image per step instead of k + 2; same actions). ``modes="base"``: an
    RL policy chooses among its trajectories with the frozen BC base's mode weights.
    ``speed``: the waypoints x ``speed`` before the tracker (``env_controller``)."""
    inference.check_modes(kind, modes)
    kw = dict(spacing=spacing, goal=goal, sample=sample)
    if cache:
        policy = inference.make_cached_policy(model_cfg, params, anchors, kind=kind,
                                              goal_changes=env_cfg.route_goals, modes=modes,
                                              **kw)
    elif kind == "rl":
        policy = inference.make_rl_policy(model_cfg, params, anchors, modes=modes, **kw)
    else:
        policy = inference.make_policy(model_cfg, params, anchors, **kw)
    return inference.env_controller(policy, env_cfg, model_cfg, speed)
