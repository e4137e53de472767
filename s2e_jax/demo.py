"""``s2e demo``: the README's main job, the pipeline at a small size (a CPU, minutes).

    collect expert demonstrations (train scenes) -> shards -> K-means anchors ->
    AGDM (BC) pretraining -> a few RAM + PPO iterations from the exported BC policy ->
    a NavBench-MJX subset (held-out scenes) for BC, BC + RAM-PPO ("full"), the privileged
    expert and the straight-to-goal reference -> results table (SR / RC / CT / SPL with 95%
    intervals), top-down plots, a camera video.

``--preset gpu`` runs the same at full size (the whole suite).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from envs import expert, viz
from envs.config import TASKS
from s2e_jax import evaluate, ppo, pretrain
from s2e_jax.data import collect
from s2e_jax.data.collect import CollectConfig
from s2e_jax.data.loader import LoaderConfig
from s2e_jax.finetune import FinetuneConfig
from s2e_jax.models.config import named
from s2e_jax.pretrain import PretrainConfig
from s2e_jax.restore import restore_run
from s2e_jax.run import Run, free_compiled, progress

_DEMO_MODEL = dataclasses.replace(named("tiny"), image_size=32, cnn_widths=(16, 32),
                                  d_model=64, heads=4, encoder_layers=2, decoder_layers=2,
                                  context=4, horizon=10, num_anchors=8)


SMALL_RL = 50     # fewer RAM-PPO iterations than this: the table says RL cannot show yet


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    name: str = "demo"
    out_dir: str = "runs"
    seed: int = 0
    # measured on 2 CPU cores: 300 steps of batch 32 on 1.7k frames gave a BC with SR 0 on
    # the subset; 1,000 steps of batch 64 on 9.6k frames SR 0.65 in `empty` (RESULTS.md)
    collect: CollectConfig = CollectConfig(tasks=("empty", "both"), episodes_per_task=40,
                                           worlds=40, steps=200)
    pretrain: PretrainConfig = PretrainConfig(
        model=_DEMO_MODEL, data=LoaderConfig(batch_size=64, threads=4), steps=1000, warmup=50,
        lr=1e-3, log_every=50, eval_every=500, eval_batches=4, checkpoint_every=500)
    # RAM + PPO after BC (controller "full"); 0 iterations skips it
    finetune: FinetuneConfig = FinetuneConfig(envs=16, iterations=3,
                                              ppo=ppo.PPOConfig(horizon=8, minibatch=64,
                                                                epochs=2))
    eval_tasks: tuple[str, ...] = ("empty", "both")
    controllers: tuple[str, ...] = ("bc", "expert", "straight")
    eval_scenes: int = 8              # NavBench-MJX subset: its first scenes ...
    eval_routes: int = 1              # ... and routes, on every eval task
    eval_steps: int = 150


def presets() -> dict[str, DemoConfig]:
    base = DemoConfig()
    tiny = dataclasses.replace(
        base, collect=dataclasses.replace(base.collect, tasks=("empty",), episodes_per_task=2,
                                          worlds=2, steps=40, min_steps=10),
        pretrain=dataclasses.replace(base.pretrain, steps=4, log_every=2, eval_every=4,
                                     eval_batches=1, checkpoint_every=4, warmup=1,
                                     data=LoaderConfig(batch_size=4, threads=2)),
        finetune=dataclasses.replace(base.finetune, envs=4, iterations=1,
                                     ppo=ppo.PPOConfig(horizon=4, minibatch=8, epochs=1)),
        eval_tasks=("empty",), controllers=("bc", "expert"), eval_scenes=2, eval_steps=10)
    gpu = dataclasses.replace(
        base, collect=dataclasses.replace(base.collect, tasks=("empty", "obstacle",
                                                               "pedestrian", "both"),
                                          episodes_per_task=1024, worlds=512, steps=250),
        pretrain=dataclasses.replace(base.pretrain, model=named("small"), steps=20_000,
                                     data=LoaderConfig(batch_size=256)),
        finetune=dataclasses.replace(base.finetune, envs=1024, iterations=300,
                                     ppo=ppo.PPOConfig()),
        eval_tasks=("empty", "obstacle", "pedestrian", "both"), eval_scenes=26, eval_routes=4,
        eval_steps=250)
    return {"default": base, "tiny": tiny, "gpu": gpu}


def run(cfg: DemoConfig) -> dict:
    import jax

    for c in cfg.controllers:
        if c != "bc" and c not in expert.CONTROLLERS:
            raise ValueError(f"controllers: unknown {c!r} (known: bc, "
                             f"{', '.join(expert.CONTROLLERS)})")
    model = cfg.pretrain.model
    results: dict[str, dict[str, dict[str, float]]] = {}
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        # 1. expert demonstrations -> shards (frames at the model's resolution)
        data_dir = str(run_.path("data", "sim"))
        cam = dataclasses.replace(cfg.collect.camera, height=model.image_size,
                                  width=model.image_size)
        collect.run(dataclasses.replace(cfg.collect, out=data_dir, camera=cam, seed=cfg.seed,
                                        overwrite=True))
        free_compiled()
        # 2-3. anchors (computed by pretraining when missing) and BC pretraining
        pcfg = dataclasses.replace(cfg.pretrain, name="pretrain", out_dir=str(run_.dir),
                                   data=dataclasses.replace(cfg.pretrain.data,
                                                            sources=(data_dir,)))
        pre = pretrain.run(pcfg)
        offline = pre.metrics
        free_compiled()
        bc, _ = restore_run(pre.dir)
        params, anchors = bc["params"], bc["anchors"]
        controllers = list(cfg.controllers)
        rl_params = None
        if cfg.finetune.iterations > 0:
            # 4. RAM + PPO from the exported BC policy
            from s2e_jax import export, finetune

            policy_file = export.run(export.ExportConfig(run=str(pre.dir)))
            fcfg = dataclasses.replace(cfg.finetune, name="finetune", out_dir=str(run_.dir),
                                       policy=str(policy_file), scratch=False,
                                       spacing=cfg.collect.spacing)
            rl_params = restore_run(finetune.run(fcfg).dir)[0]["params"]
            free_compiled()
            controllers.append("full")
        # 5. a NavBench-MJX subset (held-out scenes), every task in one batch per controller
        import jax.numpy as jp

        from s2e_jax import evaluate

        bench = evaluate.NavBenchConfig(scenes=cfg.eval_scenes, routes=cfg.eval_routes,
                                        steps=cfg.eval_steps)
        episodes = evaluate.suite(bench, cfg.eval_tasks)
        env_cfg = evaluate.bench_env("wheeled", model.image_size, model.context, model.horizon)
        policy = dict(env_cfg=env_cfg, model=model, spacing=cfg.collect.spacing)
        drivers = {c: evaluate.Driver(kind=c, env_cfg=env_cfg) for c in controllers}
        if "bc" in drivers:
            drivers["bc"] = evaluate.Driver(kind="bc", **policy, weights={
                "params": params, "anchors": jp.asarray(anchors)})
        if "full" in drivers:
            drivers["full"] = evaluate.Driver(kind="rl", **policy, weights={
                "params": rl_params, "anchors": jp.asarray(anchors)})
        results: dict = {}
        for i, (ctrl, driver) in enumerate(progress(list(drivers.items()),
                                                    desc="NavBench-MJX subset")):
            metrics, traj, lay = evaluate.run_suite(driver, episodes, bench.steps,
                                                    len(episodes["scene"]),
                                                    record=ctrl == "bc")
            for task in cfg.eval_tasks:
                sel = np.flatnonzero(episodes["task"] == TASKS.index(task))
                s = evaluate.summarize({k: metrics[k][sel] for k in evaluate.METRICS})
                results.setdefault(ctrl, {}).setdefault("wheeled", {})[task] = s
                run_.log(i, {f"{task}/{ctrl}/{evaluate.LABELS[k]}": v["mean"]
                             for k, v in s.items()})
                j = sel[0]
                done = traj["done"][:, j]
                n = int(done.argmax()) + 1 if done.any() else cfg.eval_steps
                one = jax.tree.map(lambda a, j=j: a[j], lay)
                viz.topdown_png(run_.path(f"topdown_{task}_{ctrl}.png"), one,
                                traj["xy"][:n, j], traj["ped"][:n, j],
                                title=f"{ctrl} on {task} (held-out)")
                if ctrl == "bc" and task == cfg.eval_tasks[-1]:
                    viz.rollout_video(run_.path(f"rollout_{task}_{ctrl}.mp4"), one,
                                      traj["frame"][:n, j], traj["xy"][:n, j],
                                      traj["yaw"][:n, j], traj["ped"][:n, j])
        table = results_table(results, cfg, offline)
        run_.path("results.md").write_text(table)
        evaluate.sr_plot(run_.path("sr.png"), results)
        run_.path("results.json").write_text(json.dumps({"closed_loop": results,
                                                         "offline": offline}, indent=2))
        print(table)
        runs = " ".join(p.name + "/" for p in sorted(run_.dir.glob("*-2*")) if p.is_dir())
        print(f"\ndemo outputs: {run_.dir}\n  results.md, sr.png, topdown_*.png, rollout_*.mp4, "
              f"tb/, data/sim (shards + anchors), runs with checkpoints: {runs}")
    return results


def results_table(results: dict, cfg: DemoConfig, offline: dict) -> str:
    """Markdown: per task and controller SR / RC / CT / SPL (mean and 95% interval)."""
    m = cfg.pretrain.model
    head = (f"{evaluate.VERSION} subset: {cfg.eval_scenes} held-out scenes x "
            f"{cfg.eval_routes} route(s) per task, {cfg.eval_steps}-step episodes, "
            f"{m.image_size}x{m.image_size} camera. bc = AGDM pretraining, "
            f"{cfg.pretrain.steps} steps on the collected demonstrations (offline minADE "
            f"{offline.get('eval/min_ade_m', float('nan')):.3f} m, mAP "
            f"{offline.get('eval/map', float('nan')):.3f}); full = bc + "
            f"{cfg.finetune.iterations} RAM-PPO iterations.")
    if 0 < cfg.finetune.iterations < SMALL_RL:
        head += (f" At this size ({cfg.finetune.iterations} iterations of "
                 f"{cfg.finetune.envs} worlds x {cfg.finetune.ppo.horizon} steps) RL cannot "
                 f"move the success rate measurably: the zero-gated RAM starts as the BC "
                 f"policy, so a bc / full gap here is episode noise. The RL gain is measured at "
                 f"GPU size (`s2e demo --preset gpu`, RESULTS.md).")
    return evaluate.markdown(results, head)
