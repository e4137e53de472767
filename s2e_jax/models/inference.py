"""The one inference function: ``policy(obs, rng) -> waypoints`` (metres, robot frame).

Shared by closed-loop evaluation, RL and export. ``obs`` is the env's observation (batched):
``frames [B, k+1, H, W, 3] uint8``, ``goal_point [B, 2]`` in metres, ``goal_image``. The goal
point is normalised by the training data's waypoint ``spacing``; the output is the most likely
(or a sampled) trajectory shape times its mode's velocity scale times the spacing.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jp

from s2e_jax import distributions as dist
from s2e_jax import losses
from s2e_jax.models.config import ModelConfig
from s2e_jax.models.policy import S2EPolicy

GOAL_MODES = {"none": 0, "image": 1, "point": 2, "both": 3}


def model_obs(obs: dict, spacing: float) -> dict:
    """Env observation (goal point in metres) -> model input (goal point / spacing)."""
    return dict(frames=obs["frames"], goal_image=obs["goal_image"],
                goal_point=obs["goal_point"] / spacing)


def gmm_action(gmm: dist.GMM, scale: jax.Array, rng: jax.Array, sample: bool):
    """(normalised waypoints [B, T, 2] = shape x the mode's scale, mode [B])."""
    if sample:
        shape, mode = dist.sample(gmm, rng)
    else:
        shape, mode = dist.most_likely(gmm), jp.argmax(gmm.logits, -1)
    sc = jp.take_along_axis(scale, mode[:, None], -1)
    return shape * sc[:, :, None], mode


def _check_goal(goal: str) -> int:
    if goal not in GOAL_MODES:
        raise ValueError(f"goal must be one of {list(GOAL_MODES)}, got {goal!r}")
    return GOAL_MODES[goal]


def make_policy(cfg: ModelConfig, params, anchors: jax.Array, *, spacing: float = 0.25,
                goal: str = "both", sample: bool = False) -> Callable:
    """``policy(obs, rng) -> [B, T, 2]`` metric waypoints; deterministic unless ``sample``."""
    goal_mode = _check_goal(goal)
    model = S2EPolicy(cfg)
    anchors = jp.asarray(anchors)

    def policy(obs, rng):
        b = obs["frames"].shape[0]
        out = model.apply({"params": params}, model_obs(obs, spacing), anchors,
                          jp.full((b,), goal_mode))
        if cfg.variant == "discrete":
            traj, probs = losses.predicted_trajectories(out, anchors, "discrete")
            best = jp.argmax(probs, -1)
            wp = jp.take_along_axis(traj, best[:, None, None, None], 1)[:, 0]
        else:
            wp, _ = gmm_action(losses.layer_gmm(out, -1), out["scale"][-1], rng, sample)
        return wp * spacing

    return policy


def env_controller(policy: Callable, env_cfg, model_cfg: ModelConfig):
    """An ``envs.expert.Controller`` running ``policy`` on one world's observation."""
    from envs.expert import Controller

    cam = env_cfg.camera
    if cam.history != model_cfg.context or cam.height != model_cfg.image_size \
            or cam.width != model_cfg.image_size:
        raise ValueError(
            f"env camera {cam.height}x{cam.width} with history {cam.history} does not match "
            f"the model (image_size={model_cfg.image_size}, context={model_cfg.context})")

    def act(env, state, _):
        obs = jax.tree.map(lambda x: x[None], state.obs)
        key = jax.random.fold_in(state.info["rng"], state.info["steps"])
        return policy(obs, key)[0]

    return Controller(lambda env, state: jp.zeros(()), act)


def make_rl_policy(cfg: ModelConfig, rl_params, anchors: jax.Array, *, spacing: float = 0.25,
                   goal: str = "both", sample: bool = False) -> Callable:
    """``policy(obs, rng)`` of a RAM + PPO finetuned policy (``s2e_jax.models.rl``)."""
    from s2e_jax.models.rl import RLPolicy

    goal_mode = _check_goal(goal)
    model = RLPolicy(cfg)
    anchors = jp.asarray(anchors)

    def policy(obs, rng):
        b = obs["frames"].shape[0]
        gmm, scale, _ = model.apply({"params": rl_params}, model_obs(obs, spacing),
                                    jp.full((b,), goal_mode), anchors)
        return gmm_action(gmm, scale, rng, sample)[0] * spacing

    return policy
