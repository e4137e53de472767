"""Why drawn actions fail where the most likely ones succeed: how peaked each policy's mixture
is on NavBench-MJX observations (CPU or GPU, a few minutes).

    python -m experiments.mixture_stats policy=bc=BC.msgpack,full=runs/finetune-<stamp> \\
        [steps=0,20,60] [scenes=26] [routes=1] [split=heldout|train] [train_styles=wide|mixed]
        [rl_modes=base] [out=stats.md]

Observations: the held-out suite's episodes driven by the first policy (its most likely
trajectory) for each number of steps; episodes that ended before are left out. Per policy,
steps and task (means over the observations):

- ``q_max``: weight of the argmax mode (a draw takes another mode with 1 - q_max);
- ``H_mode``: entropy of the mode weights (nats; log M when uniform);
- ``sigma``: std of a drawn waypoint of the argmax mode, sigma x scale x spacing (metres,
  mean over waypoints and axes);
- ``length``: the most likely trajectory's last waypoint, metres from the robot;
- ``spread``: expected distance of a drawn mode's last mean waypoint from the argmax mode's
  (metres): how far a mode draw alone moves the action;
- ``agree`` / ``shift``: against the first policy, how often the argmax modes agree and how far
  apart the most likely last waypoints are (metres).

A second table pools every step count and bins q_max and H_mode by the distance to the goal;
``data=DIR`` adds the goal distances the pretraining loader draws from those shards (at
``goal_max`` steps ahead at most), to compare with the suite's. The tables go to
``runs/mixture-stats-<stamp>/stats.md`` beside its config.json (and to ``out``, if given).
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Literal

import numpy as np

from envs import rollout
from envs.config import TASKS
from envs.sidewalk import SidewalkEnv
from experiments import report
from s2e_jax import cli, evaluate
from s2e_jax.config import ConfigError
from s2e_jax.data.loader import LoaderConfig, make_loader
from s2e_jax.evaluate import policy_entries
from s2e_jax.models.inference import make_mixture

COLUMNS = ("q_max", "H_mode", "sigma", "length", "spread", "agree", "shift")
BINS = (0, 2, 4, 6, 8, 12, 20, 40, 1e9)      # goal distance bins, metres


@dataclasses.dataclass(frozen=True)
class MixtureStatsConfig:
    name: str = "mixture-stats"
    out_dir: str = "runs"
    policy: tuple[str, ...] = ()        # label=path (exported policy or run folder); 1st drives
    steps: tuple[int, ...] = (0, 20, 60)
    scenes: int = 26
    routes: int = 1
    # the suite's episodes in the held-out (benchmark) or the train styles
    split: Literal["heldout", "train"] = "heldout"
    # split=train: the narrow (default), wide or mixed train styles (``eval bench.train_styles``)
    train_styles: Literal["narrow", "wide", "mixed"] = "narrow"
    # RL policies' mode weights: their own, or the BC base's (``eval rl_modes``)
    rl_modes: Literal["policy", "base"] = "policy"
    out: str = ""                       # also write the table to this file
    data: str = ""                      # a shard folder: its loader goal distances
    goal_max: int = 250                 # loader goal offset limit (steps)


def presets() -> dict[str, MixtureStatsConfig]:
    return {"default": MixtureStatsConfig()}


COMMAND = cli.Command("experiments.mixture_stats", __doc__.split("\n")[0],
                      "experiments.mixture_stats:presets", "experiments.mixture_stats:run",
                      ("policy",), variadic=True)


def observations(driver, episodes: dict, steps: int):
    """Env states ``[N]`` after ``steps`` steps of ``driver`` from each episode's start, and
    which episodes are still running."""
    import jax

    env = SidewalkEnv(driver.env_cfg)

    @jax.jit
    def run(weights, ks, kr, t, rng):
        state = jax.vmap(env.reset_to)(ks, kr, t, rng)
        if steps == 0:
            return state
        return rollout.episodes_from(env, evaluate.driver_controller(driver, weights), state, steps,
                                     record=False)[2]

    state = run(driver.weights, episodes["scene_key"], episodes["route_key"], episodes["task"],
                episodes["rng"])
    return state, np.asarray(state.done) == 0


def mixture_stats(gmm, scale, spacing: float, ref_mode=None, ref_last=None) -> dict:
    """Per-observation statistics ``{column: [B]}`` of a mixture (see the module docstring)."""
    logits = np.asarray(gmm.logits, np.float64)
    q = np.exp(logits - logits.max(-1, keepdims=True))
    q /= q.sum(-1, keepdims=True)
    h = q.argmax(-1)
    rows = np.arange(len(h))
    traj = np.asarray(gmm.mean) * np.asarray(scale)[..., None, None] * spacing   # [B, M, T, 2]
    last = traj[:, :, -1]                                                       # [B, M, 2]
    sigma = np.exp(np.asarray(gmm.log_std))[rows, h] * np.asarray(scale)[rows, h, None, None]
    out = dict(q_max=q[rows, h], H_mode=-(q * np.log(np.maximum(q, 1e-30))).sum(-1),
               sigma=sigma.mean((1, 2)) * spacing,
               length=np.linalg.norm(last[rows, h], axis=-1),
               spread=(q * np.linalg.norm(last - last[rows, h][:, None], axis=-1)).sum(-1))
    if ref_mode is not None:
        out["agree"] = (h == ref_mode).astype(np.float64)
        out["shift"] = np.linalg.norm(last[rows, h] - ref_last, axis=-1)
    return out, h, last[rows, h]


def stats_table(policies: list[tuple[str, str]], steps=(0, 20, 60), scenes: int = 26,
                routes: int = 1, split: str = "heldout", rl_modes: str = "policy",
                train_styles: str = "narrow") -> str:
    """Markdown table of the statistics of every policy (the first drives), on the suite's
    episodes in the held-out styles or (``split="train"``) the ``train_styles``; ``rl_modes``
    as ``EvalConfig.rl_modes``."""
    import jax

    episodes = evaluate.suite(evaluate.NavBenchConfig(scenes=scenes, routes=routes))
    drivers = [evaluate.load_driver(path, "wheeled", "both", 0.0, split=split,
                                    rl_modes=rl_modes, train_styles=train_styles)[0]
               for _, path in policies]
    mixtures = [jax.jit(make_mixture(d.model, d.weights["params"], d.weights["anchors"],
                                     kind=d.kind, spacing=d.spacing, modes=d.modes))
                for d in drivers]
    lines = ["| policy | steps | task | n | " + " | ".join(COLUMNS) + " |",
             "|---|---:|---|---:|" + "---:|" * len(COLUMNS)]
    pooled = {label: [] for label, _ in policies}          # (goal distance, q_max, H_mode)
    for t in steps:
        state, alive = observations(drivers[0], episodes, t)
        goal_m = np.linalg.norm(np.asarray(state.obs["goal_point"]), axis=-1)
        ref = None
        for (label, _), d, mix in zip(policies, drivers, mixtures, strict=True):
            gmm, scale = jax.device_get(mix(state.obs))
            stats, h, last = mixture_stats(gmm, scale, d.spacing, *(ref or (None, None)))
            ref = ref or (h, last)
            pooled[label].append(np.stack([goal_m, stats["q_max"], stats["H_mode"]])[:, alive])
            for i, task in enumerate(TASKS):
                sel = alive & (episodes["task"] == i)
                cells = [f"{stats[c][sel].mean():.3f}" if c in stats and sel.any() else "-"
                         for c in COLUMNS]
                lines.append(f"| {label} | {t} | {task} | {int(sel.sum())} | "
                             + " | ".join(cells) + " |")
    lines += ["", "| policy | goal distance (m) | n | q_max | H_mode |", "|---|---|---:|---:|---:|"]
    for label, parts in pooled.items():
        dist, q_max, h_mode = np.concatenate(parts, 1)
        for lo, hi in zip(BINS[:-1], BINS[1:], strict=True):
            sel = (dist >= lo) & (dist < hi)
            if sel.any():
                span = f"{lo:g}-{hi:g}" if hi < 1e9 else f"> {lo:g}"
                lines.append(f"| {label} | {span} | {int(sel.sum())} | {q_max[sel].mean():.3f} | "
                             f"{h_mode[sel].mean():.2f} |")
    return "\n".join(lines)


def data_goal_distances(source: str, goal_max: int, batches: int = 4) -> str:
    """Percentiles of the goal distance (metres) of the loader's samples from ``source``."""
    loader = make_loader(LoaderConfig(sources=(source,), batch_size=256, threads=2,
                                      goal_max=goal_max))
    d = np.concatenate([np.linalg.norm(b["goal_point"], axis=-1) * b["spacing"]
                        for b in (next(loader) for _ in range(batches))])
    return (f"data {source}, goal_max={goal_max}: goal distance median {np.median(d):.1f} m, "
            f"p90 {np.percentile(d, 90):.1f} m, max {d.max():.1f} m ({len(d)} samples)")


def run(cfg: MixtureStatsConfig) -> str:
    if not cfg.policy:
        raise ConfigError("policy: give label=path policies (the first drives)")
    if cfg.train_styles != "narrow" and cfg.split != "train":
        raise ConfigError(f"train_styles={cfg.train_styles} needs split=train")
    entries = policy_entries(cfg.policy)     # checked before anything compiles
    table = stats_table(entries, cfg.steps, cfg.scenes, cfg.routes, cfg.split, cfg.rl_modes,
                        cfg.train_styles)
    if cfg.data:
        table += "\n\n" + data_goal_distances(cfg.data, cfg.goal_max)
    return report(cfg, "stats.md", table)


def main(argv=None) -> int:
    """``python -m experiments.mixture_stats policy=LABEL=PATH,... [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
