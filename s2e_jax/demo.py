"""``s2e demo``: the README's main job, at a small size that runs on a CPU in minutes.

The pipeline grows with the project. Today it runs what exists: the MJX sidewalk scenes with
the wheeled robot and its camera, driven by the privileged expert and the straight-to-goal
reference on the four tasks, scored by SR / RC / CT / SPL, with top-down plots, a camera
video and a Markdown results table in the run folder.
"""

from __future__ import annotations

import dataclasses
import json

from envs.config import CameraConfig, EnvConfig


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    name: str = "demo"
    out_dir: str = "runs"
    tasks: tuple[str, ...] = ("empty", "obstacle", "pedestrian", "both")
    controllers: tuple[str, ...] = ("expert", "straight")
    worlds: int = 4
    steps: int = 200
    seed: int = 0
    env: EnvConfig = EnvConfig(mode="eval", split="heldout",
                               camera=CameraConfig(height=32, width=32))


def presets() -> dict[str, DemoConfig]:
    base = DemoConfig()
    return {"default": base,
            "tiny": dataclasses.replace(base, tasks=("empty",), controllers=("expert",),
                                        worlds=2, steps=20),
            "gpu": dataclasses.replace(base, worlds=256, steps=250,
                                       env=dataclasses.replace(base.env,
                                                               camera=CameraConfig()))}


def run(cfg: DemoConfig) -> dict:
    import jax
    import numpy as np

    from envs import expert, rollout, viz
    from envs.sidewalk import SidewalkEnv
    from s2e_jax.run import Run, progress

    for c in cfg.controllers:
        if c not in expert.CONTROLLERS:
            raise ValueError(f"demo.controllers: unknown {c!r} (known: {list(expert.CONTROLLERS)})")
    results: dict[str, dict[str, dict[str, float]]] = {}
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        jobs = [(t, c) for t in cfg.tasks for c in cfg.controllers]
        keys = jax.random.split(jax.random.PRNGKey(cfg.seed), cfg.worlds)
        envs_by_task = {}
        for i, (task, ctrl) in enumerate(progress(jobs, desc="demo")):
            if task not in envs_by_task:
                envs_by_task[task] = SidewalkEnv(dataclasses.replace(cfg.env, task=task))
            env = envs_by_task[task]
            fn = jax.jit(lambda k, env=env, ctrl=ctrl: rollout.episodes(
                env, expert.CONTROLLERS[ctrl], k, cfg.steps))
            metrics, traj, state = jax.device_get(fn(keys))
            summary = rollout.summarize({k: metrics[k] for k in rollout.METRICS})
            results.setdefault(task, {})[ctrl] = summary
            run_.log(i, {f"{task}/{ctrl}/{k}": v for k, v in summary.items()})
            lay = jax.tree.map(lambda a: a[0], state.info["layout"])
            n = int(np.argmax(traj["done"][:, 0])) + 1 if traj["done"][:, 0].any() else cfg.steps
            viz.topdown_png(run_.path(f"topdown_{task}_{ctrl}.png"), lay, traj["xy"][:n, 0],
                            traj["ped"][:n, 0], title=f"{ctrl} on {task}")
            if ctrl == "expert" and task == cfg.tasks[-1]:
                viz.rollout_video(run_.path(f"rollout_{task}_{ctrl}.mp4"), lay,
                                  traj["frame"][:n, 0], traj["xy"][:n, 0], traj["yaw"][:n, 0],
                                  traj["ped"][:n, 0])
        table = results_table(results, cfg)
        run_.path("results.md").write_text(table)
        run_.path("results.json").write_text(json.dumps(results, indent=2))
        print(table)
        print(f"\ndemo outputs: {run_.dir} (results.md, topdown_*.png, rollout_*.mp4, tb/)")
    return results


def results_table(results: dict, cfg: DemoConfig) -> str:
    """Markdown: one row per controller, SR / RC / CT / SPL (mean +- 95% CI) per task."""
    cols = ["success", "route_completion", "collisions", "spl"]
    short = {"success": "SR", "route_completion": "RC", "collisions": "CT", "spl": "SPL"}
    lines = [f"Closed loop on `{cfg.env.split}` scenes, {cfg.worlds} episodes per task, "
             f"{cfg.env.camera.height}x{cfg.env.camera.width} camera.", ""]
    head = "| controller | task | " + " | ".join(short[c] for c in cols) + " |"
    lines += [head, "|" + "---|" * (len(cols) + 2)]
    for task, by_ctrl in results.items():
        for ctrl, s in by_ctrl.items():
            cells = [f"{s[c]:.2f} ± {s[c + '_ci95']:.2f}" for c in cols]
            lines.append(f"| {ctrl} | {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
