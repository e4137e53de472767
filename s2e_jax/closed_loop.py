"""A policy in the closed loop: an exported BC or RL policy as an ``envs`` controller.

Used by NavBench-MJX (``s2e_jax/evaluate.py``), the demo and ``s2e collect policy=...``.
"""

from __future__ import annotations

import dataclasses

from envs.config import EnvConfig


def eval_env(image_size: int = 64, history: int = 10, horizon: int = 10, *,
             robot: str = "wheeled", task: str = "both", split: str = "heldout") -> EnvConfig:
    """An eval-mode env with the given camera and action horizon (waypoints per action)."""
    cam = dataclasses.replace(EnvConfig().camera, height=image_size, width=image_size,
                              history=history)
    return EnvConfig(robot=robot, task=task, split=split, mode="eval", camera=cam,
                     horizon=horizon)


def env_for(model_cfg, task: str, split: str = "heldout") -> EnvConfig:
    """An eval-mode env whose camera and horizon match the model's frames and context."""
    return eval_env(model_cfg.image_size, model_cfg.context, model_cfg.horizon, task=task,
                    split=split)


def policy_controller(params, anchors, model_cfg, env_cfg: EnvConfig, spacing: float,
                      goal: str = "both", sample: bool = False):
    """``sample``: act with a draw from the mixture (as RL does) instead of the most likely
    trajectory; the draw's key is the episode's rng folded with the step."""
    from s2e_jax.models.inference import env_controller, make_policy

    return env_controller(make_policy(model_cfg, params, anchors, spacing=spacing, goal=goal,
                                      sample=sample), env_cfg, model_cfg)


def rl_controller(rl_params, anchors, model_cfg, env_cfg: EnvConfig, spacing: float,
                  goal: str = "both", sample: bool = False):
    """The same for a RAM + PPO finetuned policy (``s2e_jax.models.rl``; a draw uses its
    finetuned std head)."""
    from s2e_jax.models.inference import env_controller, make_rl_policy

    return env_controller(make_rl_policy(model_cfg, rl_params, anchors, spacing=spacing,
                                         goal=goal, sample=sample), env_cfg, model_cfg)


def controller(kind: str, params, anchors, model_cfg, env_cfg: EnvConfig, spacing: float,
               goal: str = "both", sample: bool = False):
    """The controller of an exported policy of ``kind`` ``bc`` or ``rl`` (``load_any``)."""
    make = rl_controller if kind == "rl" else policy_controller
    return make(params, anchors, model_cfg, env_cfg, spacing, goal, sample)
