"""Batched closed-loop episodes of a controller (the ``s2e rollout`` command that runs them
is the job ``s2e_jax/rollout.py``).

``episodes`` runs every world until it terminates or times out (finished worlds are frozen),
as one jitted ``lax.scan``, and returns per-episode metrics (success, route completion,
collisions, SPL) and the trajectories for plots and videos.
"""

from __future__ import annotations

import jax
import jax.numpy as jp
import numpy as np

METRICS = ("success", "route_completion", "collisions", "spl")


def episodes(env, controller, keys: jax.Array, steps: int, record: bool = True):
    """Run one episode per key with an ``envs.expert.Controller``.

    Returns ``(metrics {name: [B]}, traj {name: [T, B, ...]}, final state)``.
    """
    return episodes_from(env, controller, jax.vmap(env.reset)(keys), steps, record)


def episodes_from(env, controller, state, steps: int, record: bool = True):
    """``episodes`` from given initial states ``[B]`` (e.g. ``env.reset_to`` per world)."""
    plan = jax.vmap(lambda st: controller.init(env, st))(state)

    def body(carry, _):
        s, finished, plan = carry
        action = jax.vmap(lambda st, p: controller.act(env, st, p))(s, plan)
        if controller.carries:
            action, nxt_plan = action
        nxt = jax.vmap(env.step)(s, action)

        def keep(a, b):
            f = finished.reshape(finished.shape + (1,) * (a.ndim - 1))
            return jp.where(f, a, b)

        s = jax.tree.map(keep, s, nxt)
        if controller.carries:
            plan = jax.tree.map(keep, plan, nxt_plan)
        finished = finished | (nxt.done > 0)
        xy, yaw = jax.vmap(env.robot.pose)(s.data.qpos)
        out = dict(xy=xy, yaw=yaw, ped=s.info["ped_pos"], done=finished)
        if record:
            out["frame"] = s.obs["frames"][:, -1]
        if controller.record is not None:
            out.update(jax.vmap(controller.record)(plan))
        return (s, finished, plan), out

    finished = jp.zeros(state.done.shape[0], bool)
    (state, _, _), traj = jax.lax.scan(body, (state, finished, plan), None, length=steps)
    m = {k: state.metrics[f"episode/{k}"] for k in METRICS}
    m["arrived"] = (state.info["terminal_reason"] == 1).astype(jp.float32)
    m["offwalk"] = (state.info["terminal_reason"] == 2).astype(jp.float32)
    m["fell"] = (state.info["terminal_reason"] == 4).astype(jp.float32)
    return m, traj, state


def summarize(metrics: dict[str, np.ndarray]) -> dict[str, float]:
    """Mean and 95% normal interval of each per-episode metric."""
    out = {}
    for k, v in metrics.items():
        v = np.asarray(v, np.float64)
        out[k] = float(v.mean())
        out[f"{k}_ci95"] = float(1.96 * v.std(ddof=1) / np.sqrt(len(v))) if len(v) > 1 else 0.0
    return out
