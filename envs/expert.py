"""A privileged expert: path following plus avoidance on ground-truth geometry.

Each step it rolls out a fan of constant-(v, w) arcs over the action horizon, scores them by
progress towards a carrot on the reference path, clearance from obstacles and from pedestrians
(constant-velocity prediction) and staying on the walkable area, and returns the best arc as
the policy's action type: ``[horizon, 2]`` waypoints in the robot frame. Unbatched; vmap it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jp
import numpy as np

from envs import scene as scene_lib
from envs.sidewalk import SidewalkEnv, State, yaw_rotate

# numpy, not jax: a module first imported inside a trace must not create arrays there
_V = np.array([0.0, 0.35, 0.7, 1.05, 1.4], np.float32)
_W = np.linspace(-1.4, 1.4, 13, dtype=np.float32)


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


def _predict_pedestrians(layout, pos, vel, horizon: int, dt: float) -> jax.Array:
    """Privileged prediction with the pedestrians' own kinematics -> ``[horizon, NP, 2]``."""

    def body(c, _):
        p, v = scene_lib.move_pedestrians(layout, *c, dt)
        return (p, v), p

    return jax.lax.scan(body, (pos, vel), None, length=horizon)[1]


# cost-to-goal field over a grid of the street around start and goal
RES = 0.25
NX, NY = 192, 96          # 48 m x 24 m
CLEARANCE = 0.33          # robot half width plus margin, for static obstacles
ITERS = 360


class Plan(NamedTuple):
    """Per-world planner state: ``field [NX, NY]`` metres-to-goal (inf: blocked), ``origin [2]``."""

    field: jax.Array
    origin: jax.Array
    near: jax.Array          # [NX, NY] 1 within 0.25 m of a blocked cell, 0.5 within 0.5 m


def _cells(origin: jax.Array) -> jax.Array:
    ix, iy = jp.meshgrid(jp.arange(NX), jp.arange(NY), indexing="ij")
    return origin + (jp.stack([ix, iy], -1) + 0.5) * RES                # [NX, NY, 2]


def plan(env: SidewalkEnv, state: State) -> Plan:
    """Wavefront (8-neighbour Dijkstra by relaxation) from the goal over the free walkable
    area, static obstacles inflated by the robot's half width. Computed once per episode."""
    layout = state.info["layout"]
    origin = jp.stack([jp.minimum(layout.start[0], layout.goal[0]) - 9.0, -NY * RES / 2])
    c = _cells(origin)
    offs = jp.array([[0.0, 0.0], [0.25, 0.0], [-0.25, 0.0], [0.0, 0.25], [0.0, -0.25]])
    free = scene_lib.walkable(layout, c[..., None, :] + offs).all(-1)
    d_box = _box_distance(c, layout).min(-1)
    d_rnd = jp.where(layout.round_on, jp.linalg.norm(c[..., None, :] - layout.round_pos, axis=-1)
                     - layout.round_radius, 1e3).min(-1)
    free &= jp.minimum(d_box, d_rnd) > CLEARANCE
    goal = jp.linalg.norm(c - layout.goal, axis=-1) < 0.6
    free |= goal
    dilate = lambda m: jax.lax.reduce_window(m, 0.0, jax.lax.max, (3, 3), (1, 1), "SAME")
    near1 = dilate((~free).astype(jp.float32))
    near2 = dilate(near1)
    near = jp.maximum(near1, 0.5 * near2)
    weight = 1.0 + 3.0 * near                     # keep to the middle of passages
    inf = jp.float32(jp.inf)
    field = jp.where(goal, 0.0, inf)
    shifts = [(dx, dy, RES * (2.0 ** 0.5 if dx and dy else 1.0))
              for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]

    def relax(_, f):
        p = jp.pad(f, 1, constant_values=inf)
        best = f
        for dx, dy, cost in shifts:
            best = jp.minimum(best, p[1 + dx:1 + dx + NX, 1 + dy:1 + dy + NY] + cost * weight)
        return jp.where(free, best, inf)

    return Plan(jax.lax.fori_loop(0, ITERS, relax, field), origin, near)


def _lookup(p: Plan, xy: jax.Array, grid: jax.Array | None = None, outside=jp.inf):
    idx = jp.floor((xy - p.origin) / RES).astype(jp.int32)
    inside = (idx[..., 0] >= 0) & (idx[..., 0] < NX) & (idx[..., 1] >= 0) & (idx[..., 1] < NY)
    grid = p.field if grid is None else grid
    v = grid[jp.clip(idx[..., 0], 0, NX - 1), jp.clip(idx[..., 1], 0, NY - 1)]
    return jp.where(inside, v, outside)


def act(env: SidewalkEnv, state: State, p: Plan) -> jax.Array:
    """The expert's action ``[horizon, 2]`` (robot frame, metres) for one world."""
    local, cost, _ = scores(env, state, p)
    return local[jp.argmin(cost)]


def scores(env: SidewalkEnv, state: State, p: Plan):
    """The candidate arcs ``[K, horizon, 2]``, their costs ``[K]`` and ``unsafe [K]``: whether
    an arc hits a static obstacle, leaves the walkable area or comes within 0.05 m of a
    pedestrian's predicted path within 1.2 s."""
    cfg = env.cfg
    layout = state.info["layout"]
    xy, yaw = env.robot.pose(state.data.qpos)
    local = _arcs(cfg.horizon, cfg.control_dt)                       # [K, T, 2]
    world = xy + yaw_rotate(local, yaw)
    t = (jp.arange(cfg.horizon) + 1) * cfg.control_dt
    soon = t <= 1.2

    f = _lookup(p, world)                                            # [K, T]
    blocked = ~jp.isfinite(f)
    here = _lookup(p, xy)
    end = jp.where(blocked[:, -1], jp.where(jp.isfinite(here), here, 1e3) + 5.0, f[:, -1])
    cost = end + 0.2 * jp.where(blocked, 5.0, f - end[:, None]).mean(-1)
    unsafe = (blocked & soon).any(-1)
    cost += 100.0 * unsafe + 10.0 * blocked.mean(-1)
    cost += 1.5 * _lookup(p, world, p.near, 1.0).mean(-1)
    # near the goal the field is flat inside its 0.6 m disc: aim at the goal itself
    cost += 0.5 * jp.linalg.norm(world[:, -1] - layout.goal, axis=-1) * (here < 1.5)

    # pedestrians: two footprint circles along the heading vs their predicted positions
    heading = yaw + jp.arctan2(jp.gradient(local[..., 1], axis=-1),
                               jp.gradient(local[..., 0], axis=-1) + 1e-6)
    ax = jp.stack([jp.cos(heading), jp.sin(heading)], -1) * 0.17
    centres = jp.stack([world + ax, world - ax], -2)                 # [K, T, 2, 2]
    ped_t = _predict_pedestrians(layout, state.info["ped_pos"], state.info["ped_vel"],
                                 cfg.horizon, cfg.control_dt)        # [T, NP, 2]
    d_ped = jp.where(layout.ped_on, jp.linalg.norm(centres[..., None, :] - ped_t[None, :, None],
                                                   axis=-1) - scene_lib.PED_RADIUS, 1e3)
    clear = d_ped.min(-1).min(-1) - 0.3                              # [K, T]
    near_ped = ((clear < 0.05) & soon).any(-1)
    cost += 60.0 * near_ped + 20.0 * (clear < 0.0).mean(-1)
    cost += 2.0 * jp.maximum(0.4 - clear, 0.0).mean(-1)
    return local, cost, unsafe | near_ped


def straight_to_goal(env: SidewalkEnv, state: State, _=None) -> jax.Array:
    """Lower reference: drive straight at the goal point (no avoidance, no path)."""
    goal = state.obs["goal_point"]
    t = (jp.arange(env.cfg.horizon) + 1) / env.cfg.horizon
    step = goal / jp.maximum(jp.linalg.norm(goal), 1e-6) * jp.minimum(
        jp.linalg.norm(goal), env.robot.v_max * env.cfg.control_dt * env.cfg.horizon)
    return t[:, None] * step[None]


def random_policy(env: SidewalkEnv, state: State, _=None) -> jax.Array:
    """Lower reference: a random arc from the expert's fan."""
    local = _arcs(env.cfg.horizon, env.cfg.control_dt)
    key = jax.random.fold_in(state.info["rng"], state.info["steps"])
    return local[jax.random.randint(key, (), 0, local.shape[0])]


class Controller(NamedTuple):
    """``init(env, state) -> carry`` once per episode; ``act(env, state, carry) -> [T, 2]``,
    or ``-> ([T, 2], next carry)`` when ``carries`` (e.g. a policy's feature cache);
    ``record(carry) -> {name: []}`` extra per-step outputs of a rollout (None: none)."""

    init: Any
    act: Any
    carries: bool = False
    record: Any = None


# -- the lapsing expert: perturbed states with the expert's recovery from them ----------------


class Lapse(NamedTuple):
    """Carry of the lapsing expert: the plan, steps of the lapse left, its arc, whether the
    last action was a lapse (an arc the expert would not have chosen)."""

    plan: Plan
    left: jax.Array
    arc: jax.Array
    lapsed: jax.Array


def lapsing(prob: float, steps: int = 3) -> Controller:
    """The expert with lapses (DART-style recovery data): at each step not in a lapse it starts
    one with probability ``prob``, driving a random arc of its fan for ``steps`` steps, except
    where that arc would collide or leave the walkable area within 1.2 s (the lapse then ends).
    ``record`` gives ``lapse``: whether the step's action was a lapse, for cutting the labels
    that would teach it (``s2e_jax.data.collect.segments``)."""

    def init(env, state):
        return Lapse(plan(env, state), jp.int32(0), jp.int32(0), jp.bool_(False))

    def act_(env, state, c: Lapse):
        local, cost, unsafe = scores(env, state, c.plan)
        key = jax.random.fold_in(jax.random.fold_in(state.info["rng"], state.info["steps"]), 1)
        k_start, k_arc = jax.random.split(key)
        start = (c.left == 0) & (jax.random.uniform(k_start) < prob)
        arc = jp.where(start, jax.random.randint(k_arc, (), 0, local.shape[0]), c.arc)
        left = jp.where(start, steps, c.left)
        best = jp.argmin(cost)
        ok = (left > 0) & ~unsafe[arc]
        chosen = jp.where(ok, arc, best)
        nxt = Lapse(c.plan, jp.where(ok, left - 1, 0).astype(jp.int32), arc.astype(jp.int32),
                    ok & (chosen != best))
        return local[chosen], nxt

    return Controller(init, act_, carries=True, record=lambda c: {"lapse": c.lapsed})


def _no_init(env, state):
    return jp.zeros(())


CONTROLLERS = {"expert": Controller(plan, act),
               "straight": Controller(_no_init, straight_to_goal),
               "random": Controller(_no_init, random_policy)}
