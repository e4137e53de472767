"""BC vs Full (BC + RAM-PPO) on the four NavBench-MJX tasks, with the ablations beside them.

From one exported BC policy (``s2e export RUN``), each method trains for ``minutes`` of wall
clock (compile included) in the train scenes, then every method and the references run on
the held-out suite:

- ``full``: RAM + PPO (only the RAM branches, the std head and the value net train);
- ``decft``: DecFT-RL, RL directly on the action-decoder layers from the pretrained weights;
- ``ppo-scratch``: S2E-PPO, PPO on all parameters from a random init (same model config);
- ``sft``: S2E-SFT, rollouts of the BC policy in the train scenes (collisions dropped), then
  BC finetuning from its weights on them.

Launch on the GPU machine (one H100/H200, `small` policy)::

    python3 -m experiments.bc_vs_full policy=runs/pretrain-<stamp>/policy.msgpack \\
        minutes=5 methods=full,decft,ppo-scratch,sft

Local mode (a CPU, minutes; e.g. with the demo's BC policy)::

    python3 -m experiments.bc_vs_full --preset local \\
        policy=runs/demo-<stamp>/pretrain-<stamp>/policy.msgpack

Outputs (``runs/bc-vs-full-<stamp>/``): one run folder per method (TensorBoard, checkpoints),
``curves.png`` (training success rate and return against env steps and wall clock),
``curves_tasks.png`` (training success per task: the methods train on all four tasks),
the NavBench-MJX eval folders (tables, per-episode JSONL, plots; ``navbench-sampled``: the
policies again with drawn actions; ``navbench-train-styles``: the same episodes in the train
styles, a diagnostic) and ``summary.md`` (the tables, and the train-style paired test).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys

from envs.config import TASKS
from experiments import paired_success
from s2e_jax import cli, evaluate, export, finetune, ppo, pretrain
from s2e_jax.config import ConfigError
from s2e_jax.data import collect
from s2e_jax.data.loader import LoaderConfig
from s2e_jax.finetune import FinetuneConfig
from s2e_jax.restore import load_any
from s2e_jax.run import Run, free_compiled

METHODS = ("full", "decft", "ppo-scratch", "sft")


@dataclasses.dataclass(frozen=True)
class BCvsFullConfig:
    name: str = "bc-vs-full"
    out_dir: str = "runs"
    policy: str = ""                         # the exported BC policy every method starts from
    methods: tuple[str, ...] = ("full", "decft", "ppo-scratch")
    minutes: float = 5.0                     # wall clock per RL method (compile included)
    # why these defaults (measurements in RESULTS.md): with the paper's sigma = 1 at init the
    # sampled trajectories almost never arrive and RAM-PPO learns to stand still, sigma 0.14
    # keeps them near BC's; rewards x 0.01 keep the critic's targets near 1; 4 minibatches
    # per epoch as the paper's 64 envs x 32 / 512; one task drawn per episode (task=mixed),
    # since training on `both` alone degraded the tasks it never saw. RL improves the policy
    # it acts with before the most likely trajectory, so the summary reports both ways.
    finetune: FinetuneConfig = FinetuneConfig(
        envs=2048, iterations=100_000, checkpoint_every=50, init_log_std=-2.0,
        env=dataclasses.replace(FinetuneConfig().env, task="mixed"),   # its camera too
        ppo=ppo.PPOConfig(minibatches=4, reward_scale=0.01))
    sft_episodes: int = 256                  # per task, rollouts of the BC policy
    sft_steps: int = 2000
    sft_lr: float = 5e-5
    eval: evaluate.EvalConfig = evaluate.EvalConfig()
    eval_sampled: bool = True                # also evaluate the policies with drawn actions
    # also the suite's episode keys in the train styles (bench.split=train; not the
    # benchmark): RL can win there and not in the held-out styles (RESULTS.md), so both are
    # reported
    eval_train_styles: bool = True


def presets() -> dict[str, BCvsFullConfig]:
    base = BCvsFullConfig()
    local = dataclasses.replace(
        base, minutes=1.0, sft_episodes=4, sft_steps=20,
        finetune=dataclasses.replace(base.finetune, envs=16, checkpoint_every=10,
                                     ppo=ppo.PPOConfig(horizon=8, minibatches=2, epochs=2,
                                                       reward_scale=0.01)),
        eval=evaluate.presets()["quick"])
    return {"default": base, "local": local}


def curves(path, runs: dict[str, pathlib.Path]) -> None:
    """Training success rate and mean step reward vs env steps (top) and wall clock (bottom);
    with per-task metrics (``env.task=mixed``) also ``curves_tasks.png`` beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    logged = {}                  # label -> the run's metric rows (one read per run)
    for label, run in runs.items():
        rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
        rows = [r for r in rows if "env_steps" in r]
        if rows:
            logged[label] = rows
    fig, axes = plt.subplots(2, 2, figsize=(9, 6))
    for label, rows in logged.items():
        for col, key in enumerate(("episode/success", "reward/total")):
            y = [float(r.get(key, "nan")) for r in rows]
            axes[0, col].plot([r["env_steps"] for r in rows], y, label=label)
            axes[1, col].plot([r["wall_s"] / 60 for r in rows], y, label=label)
            axes[0, col].set_title(key + " (train scenes)")
            axes[1, col].set_xlabel("wall clock [min]")
        axes[0, 0].set_xlabel("env steps")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

    # per task (env.task=mixed logs episode/success_<task>): one panel per task
    keys = [f"episode/success_{t}" for t in TASKS]
    series = {label: rows for label, rows in logged.items() if keys[0] in rows[0]}
    if not series:
        return
    fig, axes = plt.subplots(1, len(TASKS), figsize=(12, 3), sharey=True)
    for ax, key, task in zip(axes, keys, TASKS, strict=True):
        for label, rows in series.items():
            ax.plot([r["env_steps"] for r in rows], [r[key] for r in rows], label=label)
        ax.set_title(f"{task}: training success")
        ax.set_xlabel("env steps")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(pathlib.Path(path).with_name("curves_tasks.png"), dpi=110)
    plt.close(fig)


def _sft(cfg: BCvsFullConfig, root: pathlib.Path) -> pathlib.Path:
    data = root / "data-sft"
    worlds = min(cfg.sft_episodes, 512)
    collect.run(collect.CollectConfig(out=str(data), overwrite=True, policy=cfg.policy,
                                      episodes_per_task=cfg.sft_episodes, worlds=worlds,
                                      seed=1))
    base = pretrain.PretrainConfig()
    pcfg = dataclasses.replace(
        base, name="sft", out_dir=str(root), init=cfg.policy, lr=cfg.sft_lr,
        steps=cfg.sft_steps, warmup=min(100, cfg.sft_steps // 10),
        data=LoaderConfig(sources=(str(data),), batch_size=min(256, 16 * cfg.sft_episodes),
                          workers=8 if cfg.sft_steps > 100 else 0,
                          goal_max=pretrain.presets()["small"].data.goal_max),   # as BC's
        eval_every=max(cfg.sft_steps // 2, 1), checkpoint_every=max(cfg.sft_steps // 2, 1),
        eval_batches=2, log_every=max(cfg.sft_steps // 20, 1))
    return export.run(export.ExportConfig(run=str(pretrain.run(pcfg).dir)))


def _paired(pattern: pathlib.Path, labels: list[str]) -> str:
    """Each method against BC on the episodes of the eval folder matching ``pattern``."""
    (folder,) = sorted(pattern.parent.glob(pattern.name))
    eps = paired_success.load([folder / "episodes.jsonl"])
    lines = ["", "", "Paired against BC (all tasks; exact McNemar test):", ""]
    for m in labels[1:]:
        row = paired_success.compare(eps, labels[0], m)[-1]
        lines.append(f"- {m}: SR {row[f'SR {labels[0]}']:.2f} -> {row[f'SR {m}']:.2f}, "
                     f"{row[f'{m} only']} episodes won, {row[f'{labels[0]} only']} lost, "
                     f"p = {row['p (exact McNemar)']:.3g}")
    return "\n".join(lines)


def run(cfg: BCvsFullConfig) -> dict:
    if not cfg.policy:
        raise ConfigError("policy: give the exported BC policy (s2e export RUN)")
    for m in cfg.methods:
        if m not in METHODS:
            raise ConfigError(f"methods: unknown {m!r} (known: {', '.join(METHODS)})")
    evaluate.check(cfg.eval)
    _, _, model, _ = load_any(cfg.policy)
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        root = run_.dir
        runs, entries = {}, [f"bc={cfg.policy}"]
        for m in cfg.methods:
            if m == "sft":
                entries.append(f"sft={_sft(cfg, root)}")
                continue
            mode, scratch = {"full": ("ram", False), "decft": ("decft", False),
                             "ppo-scratch": ("full", True)}[m]
            fcfg = dataclasses.replace(cfg.finetune, name=m, out_dir=str(root),
                                       policy="" if scratch else cfg.policy, mode=mode,
                                       scratch=scratch, model=model, max_minutes=cfg.minutes)
            runs[m] = finetune.run(fcfg).dir
            free_compiled()
            entries.append(f"{m}={runs[m]}")
        if runs:
            curves(run_.path("curves.png"), runs)
        ecfg = dataclasses.replace(cfg.eval, out_dir=str(root), name="navbench",
                                   policy=tuple(entries))
        results = evaluate.run(ecfg)      # its policies' programs serve the drawn actions too
        from experiments.navbench import table

        md = (f"BC vs Full from `{cfg.policy}`, {cfg.minutes} min per RL method "
              f"({cfg.finetune.envs} worlds).\n\nMost likely trajectory (NavBench-MJX):\n\n"
              + table(results, ecfg.tasks))
        if cfg.eval_sampled:      # as RL acts: a draw from the mixture per step
            drawn = evaluate.run(dataclasses.replace(ecfg, name="navbench-sampled",
                                                     sample=True, references=()))
            md += ("\n\nDrawn actions (`sample=true`, as the RL methods train):\n\n"
                   + table(drawn, ecfg.tasks, only_given=True))
        free_compiled()
        if cfg.eval_train_styles:
            bench = dataclasses.replace(ecfg.bench, split="train")
            tcfg = dataclasses.replace(ecfg, name="navbench-train-styles", bench=bench,
                                       references=())
            train = evaluate.run(tcfg)
            md += ("\n\nTrain styles (`bench.split=train`: the suite's episode keys with the "
                   "train palettes and widths; not the benchmark), most likely trajectory:"
                   "\n\n" + table(train, ecfg.tasks, only_given=True)
                   + _paired(root / f"{tcfg.name}-*", [e.split("=", 1)[0] for e in entries]))
        run_.path("summary.md").write_text(md)
        print(md)
        print(f"bc-vs-full outputs: {root}")
    return results


COMMAND = cli.Command("experiments.bc_vs_full", __doc__.split("\n")[0],
                      "experiments.bc_vs_full:presets", "experiments.bc_vs_full:run")


def main(argv=None) -> int:
    """``python -m experiments.bc_vs_full [--preset P] [--show-config] key=value ...``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
