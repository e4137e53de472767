"""The NavBench episode metrics (SR, RC, CT, SPL), updated once per navigation step.

The env calls ``update`` every step and reports ``episode``; ``score`` applies the same two
functions to a whole hand-made trajectory (tests, offline analysis).

- CT (collisions): separate contacts, i.e. rising edges of the per-step contact flag.
- RC (route completion): the furthest arc length reached along the reference path (the
  projection of the robot onto it) over the path length, in [0, 1].
- SR (success): the robot came within ``goal_radius`` of the goal with fewer than
  ``max_collisions`` collisions (the episode ends on arrival).
- SPL: success x path length / max(path length, distance travelled).
"""

from __future__ import annotations

import jax
import jax.numpy as jp

from envs.scene import path_progress


def init() -> dict:
    z = jp.zeros(())
    return dict(collisions=jp.zeros((), jp.int32), in_contact=jp.zeros((), bool), progress=z,
                travelled=z, success=jp.zeros((), bool))


def update(acc: dict, xy: jax.Array, xy_prev: jax.Array, hit: jax.Array, path: jax.Array,
           goal: jax.Array, goal_radius: float, max_collisions: int):
    """One step -> ``(acc, extras)``; extras: ``new_contact, arrived, d_goal, deviation``."""
    new_contact = hit & ~acc["in_contact"]
    collisions = acc["collisions"] + new_contact.astype(jp.int32)
    progress, deviation = path_progress(path, xy)
    d_goal = jp.linalg.norm(goal - xy)
    arrived = d_goal < goal_radius
    acc = dict(collisions=collisions, in_contact=hit,
               progress=jp.maximum(acc["progress"], progress),
               travelled=acc["travelled"] + jp.linalg.norm(xy - xy_prev),
               success=arrived & (collisions < max_collisions))
    return acc, dict(new_contact=new_contact, arrived=arrived, d_goal=d_goal,
                     deviation=deviation)


def episode(acc: dict, path_len: jax.Array) -> dict:
    """``episode/{success, route_completion, collisions, spl}`` of an accumulator."""
    rc = jp.clip(acc["progress"] / jp.maximum(path_len, 1e-6), 0.0, 1.0)
    spl = acc["success"] * path_len / jp.maximum(jp.maximum(path_len, acc["travelled"]), 1e-6)
    return {"episode/success": acc["success"].astype(jp.float32),
            "episode/route_completion": rc,
            "episode/collisions": acc["collisions"].astype(jp.float32),
            "episode/spl": spl}


def score(path: jax.Array, xy: jax.Array, hits: jax.Array, goal_radius: float = 1.0,
          max_collisions: int = 3) -> dict:
    """Metrics of a trajectory ``xy [T+1, 2]`` (start first) with contact flags ``hits [T]``
    against ``path [P, 2]`` (goal = its last point); steps after arrival are ignored."""
    path = jp.asarray(path, jp.float32)
    path_len = jp.linalg.norm(jp.diff(path, axis=0), axis=-1).sum()

    def body(carry, inp):
        acc, done = carry
        x0, x1, h = inp
        new, ex = update(acc, x1, x0, h, path, path[-1], goal_radius, max_collisions)
        acc = jax.tree.map(lambda a, b: jp.where(done, a, b), acc, new)
        return (acc, done | ex["arrived"]), None

    xy = jp.asarray(xy, jp.float32)
    (acc, _), _ = jax.lax.scan(body, (init(), jp.zeros((), bool)),
                               (xy[:-1], xy[1:], jp.asarray(hits, bool)))
    return episode(acc, path_len)
