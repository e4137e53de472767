"""``s2e bench env``: nav-steps/s of the vmapped sidewalk env with its camera.

One nav-step = one 5 Hz decision: the PD controller, ``control_dt / physics_dt`` MJX substeps
with walking pedestrians, rewards, and one RGB-D render. The step is scanned ``steps`` times
inside one jit; we time the scan after a warm-up. To say what bounds the total, the same scan
is also timed with physics only (no render) and the render alone.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time

import jax
import jax.numpy as jp

from envs import render as render_lib
from envs.config import TRAINING_RENDER_NEAREST, CameraConfig, EnvConfig, SceneConfig
from envs.sidewalk import SidewalkEnv
from s2e_jax import compile_cache
from s2e_jax.run import Run, progress


@dataclasses.dataclass(frozen=True)
class BenchEnvConfig:
    name: str = "bench-env"
    out_dir: str = "runs"
    worlds: tuple[int, ...] = (1024, 4096, 8192)
    steps: int = 10                   # nav-steps per timed scan
    repeats: int = 3
    split_timing: bool = True         # also time physics-only and render-only
    # a jax.profiler trace of one timed scan per row (the step; with split_timing also the
    # render alone) under this folder, beside the optimised HLO that
    # experiments/profile_summary.py reads; "": none
    profile_dir: str = ""
    # the RL training env's renderer (finetune.env)
    env: EnvConfig = EnvConfig(task="both", scene=SceneConfig(obstacles_min=30),
                               camera=CameraConfig(height=64, width=64,
                                                   render_nearest=TRAINING_RENDER_NEAREST))


def presets() -> dict[str, BenchEnvConfig]:
    base = BenchEnvConfig()
    cam = dataclasses.replace(base.env.camera, height=32, width=32)
    return {"default": base,
            "cpu": dataclasses.replace(base, worlds=(16, 64), steps=4, repeats=2,
                                       env=dataclasses.replace(base.env, camera=cam))}


def _time(fn, *args, repeats: int) -> tuple[float, float]:
    """(compile+first-run seconds, best of ``repeats`` seconds)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best


def _scanned(env, action, steps: int):
    """jit of ``steps`` vmapped env steps. It returns the whole state: XLA drops loop-carried
    values that reach no output (the rendered frames, if only the reward came out)."""
    step = jax.vmap(env.step)

    def body(c, _):
        return step(c, action), None

    return jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps)[0])


class _Blind(SidewalkEnv):
    """A ``SidewalkEnv`` whose camera returns blank frames (another type, so its jitted step
    is traced apart from the rendering env's)."""

    def render(self, layout, ped_pos, cam_pos, cam_mat):
        blank = jp.zeros((self.cfg.camera.height, self.cfg.camera.width, 3), jp.uint8)
        return blank, jp.zeros(blank.shape[:2])


def _trace(profile_dir: str, n: int, what: str, fn, *args) -> None:
    """One call of the jitted ``fn(*args)`` traced into ``profile_dir/worlds-n/what``."""
    from s2e_jax.bench_ppo import trace_once

    trace_once(pathlib.Path(profile_dir) / f"worlds-{n}" / what, f"{what}.hlo.txt",
               fn.lower(*args).compile(), *args)


def measure(env, n: int, steps: int, repeats: int, split: bool, profile_dir: str = "") -> dict:
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    state = jax.jit(jax.vmap(env.reset))(keys)
    jax.block_until_ready(state.reward)
    action = jp.tile(jp.stack([jp.linspace(0.12, 1.2, env.cfg.horizon),
                               jp.zeros(env.cfg.horizon)], -1)[None], (n, 1, 1))
    scan = _scanned(env, action, steps)
    h0 = compile_cache.hits()
    first, best = _time(scan, state, repeats=repeats)
    hit = compile_cache.hits() > h0
    if profile_dir:
        _trace(profile_dir, n, "step", scan, state)
    out = {"worlds": n, "nav_steps_per_s": n * steps / best, "compile_s": first - best,
           "compile_cache_hit": hit, "seconds_per_scan": best}
    stats = jax.devices()[0].memory_stats() or {}
    if "peak_bytes_in_use" in stats:
        out["peak_mem_bytes_per_world"] = stats["peak_bytes_in_use"] / n
    leaves = jax.tree.leaves(state)
    out["state_bytes_per_world"] = sum(x.size * x.dtype.itemsize for x in leaves) / n
    out["active_obstacles_mean"] = float((state.info["layout"].box_on.sum(-1)
                                          + state.info["layout"].round_on.sum(-1)).mean())
    out["active_pedestrians_mean"] = float(state.info["layout"].ped_on.sum(-1).mean())
    if split:
        blind = _Blind(env.cfg)         # the same env with blank frames: physics alone
        _, best_p = _time(_scanned(blind, action, steps), state, repeats=repeats)
        cam = jax.vmap(lambda lay, pp, xp, xm: render_lib.render(lay, pp, xp, xm,
                                                                 env.cfg.camera))

        @jax.jit
        def scan_r(s):
            def body(c, _):
                cam_mat = s.data.cam_xmat[:, env.camera_id].reshape(-1, 3, 3)
                rgb, _ = cam(s.info["layout"], s.info["ped_pos"] + c,
                             s.data.cam_xpos[:, env.camera_id], cam_mat)
                return c + 1e-3, rgb
            return jax.lax.scan(body, 0.0, None, length=steps)[1]

        _, best_r = _time(scan_r, state, repeats=repeats)
        if profile_dir:
            _trace(profile_dir, n, "render", scan_r, state)
        out["physics_nav_steps_per_s"] = n * steps / best_p
        out["render_frames_per_s"] = n * steps / best_r
    return out


def run(cfg: BenchEnvConfig) -> list[dict]:
    env = SidewalkEnv(cfg.env)
    rows = []
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        for n in progress(cfg.worlds, desc="bench env"):
            row = measure(env, n, cfg.steps, cfg.repeats, cfg.split_timing, cfg.profile_dir)
            row["device"] = jax.devices()[0].device_kind
            # the levers a row depends on (0: every slot)
            row.update(contact_nearest=cfg.env.contact_nearest,
                       render_nearest=cfg.env.camera.render_nearest)
            rows.append(row)
            run_.log(n, {f"bench/{k}": v for k, v in row.items() if k != "device"})
            print(json.dumps(row), flush=True)
        run_.path("bench_env.json").write_text(json.dumps(rows, indent=2))
    return rows
