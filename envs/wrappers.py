"""Wrappers over the pure env: vmap over worlds, episode limit (truncation), auto-reset.

Models: brax ``envs/wrappers/training.py``. ``done`` is termination *or* truncation;
``info["truncation"]`` tells them apart, so value bootstrapping can treat time-outs apart.
"""

from __future__ import annotations

import jax
import jax.numpy as jp

from envs.sidewalk import State


class Wrapper:
    """Forwards what it does not override (``cfg``, ``observation_shapes``, ...) to ``env``;
    ``unwrapped`` is the pure env inside every wrapper."""

    def __init__(self, env):
        self.env = env

    @property
    def unwrapped(self):
        return self.env.unwrapped

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng)

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, action)


class EpisodeWrapper(Wrapper):
    """Ends episodes after ``episode_steps`` navigation steps, marked as truncation."""

    def __init__(self, env, episode_steps: int):
        super().__init__(env)
        self.episode_steps = episode_steps

    def reset(self, rng):
        s = self.env.reset(rng)
        return s.replace(info=dict(s.info, truncation=jp.zeros(())))

    def step(self, state, action):
        s = self.env.step(state, action)
        out_of_time = s.info["steps"] >= self.episode_steps
        truncation = jp.where(s.done > 0, 0.0, out_of_time.astype(jp.float32))
        done = jp.maximum(s.done, out_of_time.astype(jp.float32))
        return s.replace(done=done, info=dict(s.info, truncation=truncation))


class VmapWrapper(Wrapper):
    """Batched reset/step: ``reset(rng [B, 2])``, ``step(state [B], action [B, T, 2])``."""

    def reset(self, rng):
        return jax.vmap(self.env.reset)(rng)

    def step(self, state, action):
        return jax.vmap(self.env.step)(state, action)


class AutoResetWrapper(Wrapper):
    """Worlds that finish restart from a cached initial state (their own layout).

    The cache ``info["first"]`` is refreshed with new layouts by :func:`refresh_resets`
    (the finetune loop does so every ``refresh_every`` iterations, with a jitted reset),
    which keeps resets out of the per-step cost. ``info["layouts"] [B]`` counts the layouts
    each world has played (1 at reset, +1 at the first restart after a refresh);
    ``info["cache_fresh"] [B]`` says the cache holds a layout the world has not played yet.
    Before restarting, the finished episode's metrics are kept in ``info["final_metrics"]``.
    A world whose physics state turns non-finite (NaN / Inf in qpos or qvel) restarts too,
    as a truncation with zero reward, and is counted in ``info["nan_resets"] [B]``; the other
    worlds are untouched.
    """

    OWN = ("first", "final_metrics", "layouts", "cache_fresh", "nan_resets")

    def reset(self, rng):
        s = self.env.reset(rng)
        first = (s.data, s.obs, s.info)
        b = s.done.shape
        return s.replace(info=dict(s.info, first=first, final_metrics=s.metrics,
                                   layouts=jp.ones(b, jp.int32),
                                   cache_fresh=jp.zeros(b, bool),
                                   nan_resets=jp.zeros(b, jp.int32)))

    def step(self, state, action):
        first = state.info["first"]
        inner = state.replace(info={k: v for k, v in state.info.items() if k not in self.OWN})
        s = self.env.step(inner, action)
        b = s.done.shape[0]
        broken = ~(jp.isfinite(s.data.qpos.reshape(b, -1)).all(-1)
                   & jp.isfinite(s.data.qvel.reshape(b, -1)).all(-1))
        def clean(x):                    # a broken world's numbers: finite, its reward 0
            cond = jp.reshape(broken, broken.shape + (1,) * (x.ndim - 1))
            return jp.where(cond, jp.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0), x)

        s_info = dict(s.info)
        if "truncation" in s_info:
            s_info["truncation"] = jp.where(broken, 1.0, s_info["truncation"])
        s = s.replace(done=jp.where(broken, 1.0, s.done), reward=jp.where(broken, 0.0, s.reward),
                      metrics=jax.tree.map(clean, s.metrics), info=s_info)
        done = s.done > 0

        def pick(a, b):
            cond = jp.reshape(done, done.shape + (1,) * (a.ndim - done.ndim))
            return jp.where(cond, a, b)

        data = jax.tree.map(pick, first[0], s.data)
        obs = jax.tree.map(pick, first[1], s.obs)
        kept = {k: s.info[k] for k in ("truncation",) if k in s.info}
        info = jax.tree.map(pick, first[2], {k: v for k, v in s.info.items() if k in first[2]})
        fresh = state.info["cache_fresh"]
        info.update(kept, first=first, final_metrics=s.metrics,
                    layouts=state.info["layouts"] + (done & fresh).astype(jp.int32),
                    cache_fresh=fresh & ~done,
                    nan_resets=state.info["nan_resets"] + broken.astype(jp.int32))
        return s.replace(data=data, obs=obs, info=info)


def refresh_resets(state: State, fresh: State) -> State:
    """Swap in new cached initial states (new layouts, routes, pedestrian starts):
    ``fresh = env.reset(new_keys)`` of the same wrapped env. Episodes under way go on; each
    world's next restart plays its new layout."""
    return state.replace(info=dict(state.info, first=fresh.info["first"],
                                   cache_fresh=jp.ones_like(state.info["cache_fresh"])))


def wrap_for_training(env, episode_steps: int | None = None):
    """Episode limit, vmap and auto-reset, in that order."""
    env = EpisodeWrapper(env, episode_steps or env.cfg.episode_steps)
    return AutoResetWrapper(VmapWrapper(env))
