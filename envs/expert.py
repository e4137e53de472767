"""A privileged expert: path following plus avoidance on ground-truth geometry.

Each step it rolls out a fan of constant-(v, w) arcs over the action horizon, scores them by
progress towards a carrot on the reference path, clearance from obstacles and from pedestrians
(constant-velocity prediction) and staying on the walkable area, and returns the best arc as
the policy's action type: ``[horizon, 2]`` waypoints in the robot frame. Unbatched; vmap it.
"""

from __future__ import annotations

import jax
import jax.numpy as jp

from envs import scene as scene_lib
from envs.sidewalk import SidewalkEnv, State, yaw_rotate

_V = jp.array([0.0, 0.35, 0.7, 1.05, 1.4])
_W = jp.linspace(-1.4, 1.4, 13)


def _arcs(horizon: int, dt: float) -> jax.Array:
    """Robot-frame points of every candidate arc -> ``[K, horizon, 2]``."""
    v, w = jp.meshgrid(_V, _W, indexing="ij")
    v, w = v.reshape(-1), w.reshape(-1)
    t = (jp.arange(horizon) + 1) * dt
    th = w[:, None] * t[None]
    safe_w = jp.where(jp.abs(w) < 1e-6, 1e-6, w)[:, None]
    x = jp.where(jp.abs(w[:, None]) < 1e-6, v[:, None] * t, v[:, None] * jp.sin(th) / safe_w)
    y = jp.where(jp.abs(w[:, None]) < 1e-6, 0.0, v[:, None] * (1 - jp.cos(th)) / safe_w)
    return jp.stack([x, y], -1)


def _box_distance(p: jax.Array, layout: scene_lib.Layout) -> jax.Array:
    """Distance from points ``p [..., 2]`` to each box footprint -> ``[..., NB]``."""
    rel = p[..., None, :] - layout.box_pos
    c, s = jp.cos(layout.box_yaw), jp.sin(layout.box_yaw)
    lx = c * rel[..., 0] + s * rel[..., 1]
    ly = -s * rel[..., 0] + c * rel[..., 1]
    qx = jp.maximum(jp.abs(lx) - layout.box_half[:, 0], 0.0)
    qy = jp.maximum(jp.abs(ly) - layout.box_half[:, 1], 0.0)
    return jp.where(layout.box_on, jp.sqrt(qx**2 + qy**2), 1e3)


def act(env: SidewalkEnv, state: State, lookahead: float = 3.0) -> jax.Array:
    """The expert's action ``[horizon, 2]`` (robot frame, metres) for one world."""
    cfg = env.cfg
    layout = state.info["layout"]
    xy, yaw = env.robot.pose(state.data.qpos)
    local = _arcs(cfg.horizon, cfg.control_dt)                       # [K, T, 2]
    world = xy + yaw_rotate(local, yaw)
    t = (jp.arange(cfg.horizon) + 1) * cfg.control_dt

    s0, _ = scene_lib.path_progress(layout.path, xy)
    q = jp.clip((s0 + lookahead) / jp.maximum(layout.path_len, 1e-6), 0.0, 1.0)
    carrot = scene_lib._path_point(layout.path, q)
    near_goal = jp.linalg.norm(layout.goal - xy) < lookahead
    carrot = jp.where(near_goal, layout.goal, carrot)
    progress = jp.linalg.norm(world - carrot, axis=-1)               # [K, T]
    cost = progress[:, -1] + 0.3 * progress.mean(-1)

    # footprint: two circles along the heading at every waypoint
    heading = yaw + jp.arctan2(jp.gradient(local[..., 1], axis=-1),
                               jp.gradient(local[..., 0], axis=-1) + 1e-6)
    ax = jp.stack([jp.cos(heading), jp.sin(heading)], -1) * 0.17
    centres = jp.stack([world + ax, world - ax], -2)                 # [K, T, 2, 2]
    radius = 0.3
    d_box = _box_distance(centres, layout).min(-1)
    d_rnd = jp.where(layout.round_on, jp.linalg.norm(centres[..., None, :] - layout.round_pos,
                                                     axis=-1) - layout.round_radius, 1e3).min(-1)
    ped_t = state.info["ped_pos"][None] + t[:, None, None] * state.info["ped_vel"][None]
    d_ped = jp.where(layout.ped_on, jp.linalg.norm(centres[..., None, :] - ped_t[None, :, None],
                                                   axis=-1) - scene_lib.PED_RADIUS, 1e3).min(-1)
    clear = (jp.minimum(jp.minimum(d_box, d_rnd), d_ped) - radius).min(-1)   # [K, T]
    soon = t <= 1.2
    cost += 60.0 * ((clear < 0.03) & soon).any(-1) + 20.0 * (clear < 0.0).mean(-1)
    cost += 1.0 * jp.maximum(0.3 - clear, 0.0).mean(-1)

    offs = jp.array([[0.0, 0.0], [0.3, 0.3], [0.3, -0.3], [-0.3, 0.3], [-0.3, -0.3]])
    off = ~scene_lib.walkable(layout, world[..., None, :] + offs).all(-1)
    cost += 100.0 * (off & soon).any(-1) + 20.0 * off.mean(-1)
    best = jp.argmin(cost)
    return local[best]


def straight_to_goal(env: SidewalkEnv, state: State) -> jax.Array:
    """Lower reference: drive straight at the goal point (no avoidance, no path)."""
    goal = state.obs["goal_point"]
    t = (jp.arange(env.cfg.horizon) + 1) / env.cfg.horizon
    step = goal / jp.maximum(jp.linalg.norm(goal), 1e-6) * jp.minimum(
        jp.linalg.norm(goal), env.robot.v_max * env.cfg.control_dt * env.cfg.horizon)
    return t[:, None] * step[None]


def random_policy(env: SidewalkEnv, state: State) -> jax.Array:
    """Lower reference: a random arc from the expert's fan."""
    local = _arcs(env.cfg.horizon, env.cfg.control_dt)
    key = jax.random.fold_in(state.info["rng"], state.info["steps"])
    return local[jax.random.randint(key, (), 0, local.shape[0])]


CONTROLLERS = {"expert": act, "straight": straight_to_goal, "random": random_policy}
