"""Closed-loop evaluation of a policy (or a built-in controller) in the sidewalk envs.

Episodes run batched in evaluation mode (collisions counted, not terminal; success = within
1 m of the goal with fewer than 3 collisions) and are scored by SR / RC / CT / SPL.
"""

from __future__ import annotations

import dataclasses

import jax

from envs.config import EnvConfig


def env_for(model_cfg, task: str, split: str = "heldout") -> EnvConfig:
    """An eval-mode env whose camera matches the model's frames and context."""
    cam = dataclasses.replace(EnvConfig().camera, height=model_cfg.image_size,
                              width=model_cfg.image_size, history=model_cfg.context)
    return EnvConfig(task=task, split=split, mode="eval", camera=cam, horizon=model_cfg.horizon)


def evaluate(controller, env_cfg: EnvConfig, episodes: int, steps: int, seed: int = 0):
    """``(summary {metric: mean, metric_ci95}, per-episode metrics, trajectories, state)``."""
    from envs import rollout
    from envs.sidewalk import SidewalkEnv

    env = SidewalkEnv(env_cfg)
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    fn = jax.jit(lambda k: rollout.episodes(env, controller, k, steps))
    metrics, traj, state = jax.device_get(fn(keys))
    summary = rollout.summarize({k: metrics[k] for k in rollout.METRICS})
    return summary, metrics, traj, state


def policy_controller(params, anchors, model_cfg, env_cfg: EnvConfig, spacing: float,
                      goal: str = "both"):
    from s2e_jax.models.inference import env_controller, make_policy

    return env_controller(make_policy(model_cfg, params, anchors, spacing=spacing, goal=goal),
                          env_cfg, model_cfg)


def rl_controller(rl_params, anchors, model_cfg, env_cfg: EnvConfig, spacing: float,
                  goal: str = "both"):
    """The same for a RAM + PPO finetuned policy (``s2e_jax.models.rl``)."""
    from s2e_jax.models.inference import env_controller, make_rl_policy

    return env_controller(make_rl_policy(model_cfg, rl_params, anchors, spacing=spacing,
                                         goal=goal), env_cfg, model_cfg)
