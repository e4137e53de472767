"""Why BC presses into obstacles: its action against the privileged expert's on the same
observations, binned by the distance to the obstacle ahead (CPU, a few minutes).

    python -m experiments.obstacle_gap policy=BC.msgpack [drive=expert|policy] \\
        [scenes=26] [routes=1] [split=train|heldout] [train_styles=narrow|wide|mixed] \\
        [luma_min=0.1] [out=gap.md]

One driver steers (``drive``: the expert, so the policy is scored on the expert's own
states as in its training data, or the policy, so the expert is asked what it would do on
the policy's states, the DAgger question); at every step of NavBench-MJX's obstacle-task
episodes both the policy (most likely trajectory) and the expert act on the same state.
Steps are binned by the distance from the robot to the nearest obstacle surface whose
centre lies in the corridor ahead (0-6 m forward, +-0.9 m sideways, the robot frame).
Columns, means over the live steps of a bin:

- ``exp |y|`` / ``pol |y|``: lateral offset of each one's last waypoint (metres, robot
  frame): how far each swerves;
- ``turn agree``: where the expert swerves (``|y| > 0.3`` m), the share of steps the policy
  swerves to the same side by more than 0.15 m;
- ``gap``: distance between the two last waypoints (metres);
- ``exp fwd`` / ``pol fwd``: forward reach of the last waypoint (metres);
- ``best gap`` / ``q best`` / ``q max``: the mixture's mode whose last mean waypoint is
  nearest the expert's: that distance (metres), its weight, and the argmax mode's weight.
  A small best gap with ``q best`` well under ``q max`` means the mixture holds the expert's
  swerve and scores it low (a mode-weight error); a large one, that no mode holds it.

The table goes to ``runs/obstacle-gap-<stamp>/gap.md`` beside its config.json (and to
``out``, if given).
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Literal

import numpy as np

from envs import expert
from envs.config import TASKS, SceneConfig
from envs.sidewalk import SidewalkEnv, yaw_rotate
from experiments import report
from s2e_jax import cli, evaluate
from s2e_jax.config import ConfigError
from s2e_jax.models.inference import make_mixture

BINS = (0.0, 1.0, 2.0, 3.0, 4.5, 6.0)          # metres to the obstacle ahead; then "none"
CORRIDOR = (6.0, 0.9)                            # forward reach, half width (metres)


@dataclasses.dataclass(frozen=True)
class ObstacleGapConfig:
    name: str = "obstacle-gap"
    out_dir: str = "runs"
    policy: str = ""                    # an exported BC / RL policy
    drive: Literal["expert", "policy"] = "expert"
    scenes: int = 26
    routes: int = 1
    steps: int = 150
    split: Literal["train", "heldout"] = "train"
    train_styles: Literal["narrow", "wide", "mixed"] = "narrow"   # which styles split=train draws
    luma_min: float = 0.0               # env.scene.obstacle_luma_min (train split only)
    task: Literal["obstacle", "both"] = "obstacle"
    goal: Literal["both", "point", "image", "none"] = "both"     # the goal the policy is given
    out: str = ""


def presets() -> dict[str, ObstacleGapConfig]:
    return {"default": ObstacleGapConfig()}


COMMAND = cli.Command("experiments.obstacle_gap", __doc__.split("\n")[0],
                      "experiments.obstacle_gap:presets", "experiments.obstacle_gap:run")


def ahead_distance(layout, xy, yaw):
    """Distance (m) from the robot to the nearest active obstacle surface whose centre is in
    the corridor ahead, ``inf`` if none; one world."""
    import jax.numpy as jp

    def rel(p):
        return yaw_rotate(p - xy, -yaw)

    rb = rel(layout.box_pos)
    rr = rel(layout.round_pos)
    fwd, half = CORRIDOR
    in_b = layout.box_on & (rb[:, 0] > 0) & (rb[:, 0] < fwd) & (jp.abs(rb[:, 1]) < half)
    in_r = layout.round_on & (rr[:, 0] > 0) & (rr[:, 0] < fwd) & (jp.abs(rr[:, 1]) < half)
    d_b = expert._box_distance(xy, layout)
    d_r = jp.linalg.norm(layout.round_pos - xy, axis=-1) - layout.round_radius
    return jp.minimum(jp.where(in_b, d_b, jp.inf).min(), jp.where(in_r, d_r, jp.inf).min())


def paired_steps(driver, episodes: dict, steps: int, drive: str):
    """Both actions on every step: ``exp, pol [T, N, 2]`` (last waypoints), ``ahead, alive,
    best_gap, q_best, q_max [T, N]``."""
    import jax
    import jax.numpy as jp

    env = SidewalkEnv(driver.env_cfg)
    exp = expert.CONTROLLERS["expert"]
    d = driver

    @jax.jit
    def run(weights, ks, kr, t, rng):
        pol_c = evaluate.driver_controller(driver, weights)
        mixture = make_mixture(d.model, weights["params"], weights["anchors"], kind=d.kind,
                               spacing=d.spacing, goal=d.goal)
        state = jax.vmap(env.reset_to)(ks, kr, t, rng)
        plan = jax.vmap(lambda s: exp.init(env, s))(state)
        cache = jax.vmap(lambda s: pol_c.init(env, s))(state)

        def body(carry, _):
            s, finished, cache = carry
            a_exp = jax.vmap(lambda st, p: exp.act(env, st, p))(s, plan)
            a_pol, nxt_cache = jax.vmap(lambda st, c: pol_c.act(env, st, c))(s, cache)
            xy, yaw = jax.vmap(env.robot.pose)(s.data.qpos)
            ahead = jax.vmap(ahead_distance)(s.info["layout"], xy, yaw)
            gmm, scale = mixture(s.obs)
            last = gmm.mean[:, :, -1] * scale[..., None] * d.spacing           # [B, M, 2]
            q = jax.nn.softmax(gmm.logits, -1)
            near = jp.linalg.norm(last - a_exp[:, None, -1], axis=-1)          # [B, M]
            best = near.argmin(-1)
            pick = lambda x: jp.take_along_axis(x, best[:, None], 1)[:, 0]
            nxt = jax.vmap(env.step)(s, a_exp if drive == "expert" else a_pol)
            keep = lambda a, b: jp.where(finished.reshape(finished.shape + (1,) * (a.ndim - 1)),
                                         a, b)
            out = dict(exp=a_exp[:, -1], pol=a_pol[:, -1], ahead=ahead, alive=~finished,
                       best_gap=pick(near), q_best=pick(q), q_max=q.max(-1))
            s = jax.tree.map(keep, s, nxt)
            cache = jax.tree.map(keep, cache, nxt_cache)
            return (s, finished | (nxt.done > 0), cache), out

        finished = jp.zeros(state.done.shape[0], bool)
        return jax.lax.scan(body, (state, finished, cache), None, length=steps)[1]

    return jax.device_get(run(driver.weights, episodes["scene_key"], episodes["route_key"],
                              episodes["task"], episodes["rng"]))


def gap_table(out: dict, label: str) -> list[str]:
    """Markdown rows of the binned statistics (see the module docstring)."""
    alive = np.asarray(out["alive"]).reshape(-1)
    ahead = np.asarray(out["ahead"]).reshape(-1)[alive]
    e = np.asarray(out["exp"]).reshape(-1, 2)[alive]
    p = np.asarray(out["pol"]).reshape(-1, 2)[alive]
    extra = {k: np.asarray(out[k]).reshape(-1)[alive] for k in ("best_gap", "q_best", "q_max")}
    rows = []
    edges = list(zip(BINS[:-1], BINS[1:], strict=True)) + [(BINS[-1], np.inf)]
    for lo, hi in edges:
        sel = (ahead >= lo) & (ahead < hi) if np.isfinite(hi) else ~np.isfinite(ahead)
        if not sel.any():
            continue
        es, ps = e[sel], p[sel]
        swerve = np.abs(es[:, 1]) > 0.3
        agree = (np.sign(ps[swerve, 1]) == np.sign(es[swerve, 1])) & (np.abs(ps[swerve, 1]) > 0.15)
        span = f"{lo:g}-{hi:g}" if np.isfinite(hi) else "none ahead"
        rows.append(f"| {label} | {span} | {int(sel.sum())} | {np.abs(es[:, 1]).mean():.2f} | "
                    f"{np.abs(ps[:, 1]).mean():.2f} | "
                    f"{agree.mean() if swerve.any() else float('nan'):.2f} ({int(swerve.sum())}) | "
                    f"{np.linalg.norm(es - ps, axis=-1).mean():.2f} | {es[:, 0].mean():.2f} | "
                    f"{ps[:, 0].mean():.2f} | {extra['best_gap'][sel].mean():.2f} | "
                    f"{extra['q_best'][sel].mean():.2f} | {extra['q_max'][sel].mean():.2f} |")
    return rows


def run(cfg: ObstacleGapConfig) -> str:
    if not cfg.policy:
        raise ConfigError("policy: give an exported policy (BC or RL)")
    if cfg.split == "heldout" and (cfg.train_styles != "narrow" or cfg.luma_min):
        raise ConfigError("train_styles / luma_min: the held-out styles are never changed "
                          "(use split=train)")
    SceneConfig(obstacle_luma_min=cfg.luma_min)          # checks its range (ConfigError)
    evaluate.check_policy(cfg.policy)          # before anything compiles
    driver, _ = evaluate.load_driver(cfg.policy, "wheeled", cfg.goal, 0.0, split=cfg.split,
                                     train_styles=cfg.train_styles)
    scene = dataclasses.replace(driver.env_cfg.scene, obstacle_luma_min=cfg.luma_min)
    driver = dataclasses.replace(driver, env_cfg=dataclasses.replace(driver.env_cfg, scene=scene))
    eps = evaluate.suite(evaluate.NavBenchConfig(scenes=cfg.scenes, routes=cfg.routes))
    sel = eps["task"] == TASKS.index(cfg.task)
    eps = {k: v[sel] for k, v in eps.items()}
    out = paired_steps(driver, eps, cfg.steps, cfg.drive)
    styles = (f"{cfg.split} styles" if cfg.split == "heldout" else
              f"{cfg.train_styles} train styles"
              + (f", obstacle luma floor {cfg.luma_min:g}" if cfg.luma_min else ""))
    lines = [f"{cfg.task} task, {styles}, {int(sel.sum())} episodes, "
             f"{cfg.drive} drives, goal {cfg.goal}, {cfg.policy}", "",
             "| drives | obstacle ahead (m) | steps | exp \\|y\\| | pol \\|y\\| | turn agree (n) "
             "| gap | exp fwd | pol fwd | best gap | q best | q max |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    lines += gap_table(out, cfg.drive)
    table = "\n".join(lines)
    return report(cfg, "gap.md", table)


def main(argv=None) -> int:
    """``python -m experiments.obstacle_gap policy=PATH [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
