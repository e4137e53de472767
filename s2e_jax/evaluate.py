"""NavBench-MJX and ``s2e eval``: the paper's closed-loop protocol on our held-out scenes.

The suite (version ``VERSION``) is a fixed set of ``scenes`` held-out streets x ``routes``
start/goal pairs x the four tasks (empty, obstacle, pedestrian, both). Its keys derive from a
root of its own (``ROOT_SEED``) and its layouts are drawn from the ``heldout`` distribution
only (styles, widths and colours never seen in training; training refuses ``split=heldout``).
The four tasks of a (scene, route) share the street, the route and the placements, so tasks
differ only in what is switched on. ``assets/navbench/<VERSION>.json`` pins the suite: a test
regenerates it and fails if the scene generator changed it (then bump ``VERSION``).

Episodes of every task run batched, in evaluation mode (collisions counted, not terminal;
success = within 1 m of the goal with fewer than 3 collisions), for 250 steps (50 s).
On a GPU, ``s2e eval`` compiles with ``--xla_gpu_deterministic_ops=true`` (``deterministic``,
on by default): without it two evals of one policy on one H200 differed in 66 of 416
episodes; with it they repeat bit for bit, at no measured cost (RESULTS.md, 2026-12-21).

    s2e eval --policy runs/pretrain-<stamp>/policy.msgpack          # + expert/straight/random
    s2e eval --preset quick --policy bc=A.msgpack --policy full=B.msgpack
    s2e eval --preset quick references=expert tasks=empty,both

Outputs in the run folder: ``results.md`` (per task: SR, RC, CT, SPL, falls, mean and 95%
interval), ``results.csv``, ``results.json``, ``episodes.jsonl`` (one line per episode),
``sr.png``, top-down plots ``topdown/<controller>_<task>_<i>.png`` and optional videos.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import os
import pathlib
import warnings
from typing import Literal

import numpy as np

from envs import assets_dir, expert, rollout, scene, viz
from envs.config import TASKS, EnvConfig
from envs.robots import ROBOTS
from envs.scene import task_index
from envs.sidewalk import SidewalkEnv
from s2e_jax import closed_loop
from s2e_jax.checkpoint import CheckpointError, load_policy, read_config
from s2e_jax.config import ConfigError
from s2e_jax.restore import load_any
from s2e_jax.run import Run, progress

VERSION = "navbench-mjx-v1"
ROOT_SEED = 2_611_000_017      # the suite's own root key; nothing else derives keys from it
METRICS = ("success", "route_completion", "collisions", "spl", "fell")
LABELS = {"success": "SR", "route_completion": "RC", "collisions": "CT", "spl": "SPL",
          "fell": "falls"}
REFERENCES = ("expert", "straight", "random")


@dataclasses.dataclass(frozen=True)
class NavBenchConfig:
    scenes: int = 26               # held-out streets
    routes: int = 4                # start/goal pairs per scene (each run on every task)
    steps: int = 250               # episode limit: 50 s at 5 Hz
    # "train": the same seeds drawn from the train styles (palettes, widths, obstacle sizes
    # seen in training; layouts still new): a diagnostic of in-distribution success beside
    # the benchmark, labelled as such; NavBench-MJX itself is "heldout"
    split: Literal["heldout", "train"] = "heldout"
    # which train styles ``split="train"`` draws: "narrow" (the default training styles),
    # "wide" or "mixed" (env.scene.train_styles); with split=heldout only narrow
    train_styles: Literal["narrow", "wide", "mixed"] = "narrow"
    # the pedestrian model (same layouts): "reactive" social-force pedestrians run the suite
    # as VERSION + "-reactive"
    pedestrians: Literal["scripted", "reactive"] = "scripted"
    # the goal the policies see: "final", the episode's goal (the benchmark); "route", the
    # next waypoint of the planned route (its turns onto and off the crosswalk, then the
    # goal; env.route_goals), the paper's chaining of local navigation along a planner's
    # waypoints: the suite runs as VERSION + "-route" (same episodes, same success test)
    goals: Literal["final", "route"] = "final"


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    name: str = "eval"
    out_dir: str = "runs"
    # exported policy files or run folders (pretraining or finetuning); "label=path" names a row
    policy: tuple[str, ...] = ()
    references: tuple[str, ...] = REFERENCES
    tasks: tuple[str, ...] = TASKS
    robots: tuple[str, ...] = ("wheeled",)
    # legged robots: "legged" walks them on simulated legs under the shipped walking policy
    # (a fall is a failure), "ideal" slides a planar base, "auto" walks those that have a
    # shipped walking policy and slides the others
    locomotion: Literal["ideal", "legged", "auto"] = "ideal"
    bench: NavBenchConfig = NavBenchConfig()
    goal: Literal["point", "image", "both"] = "both"
    # policies act with a draw from their mixture (mode from the scores, then the Gaussian;
    # an RL policy with its finetuned std), as in RL training; default: the most likely
    sample: bool = False
    # how an RL policy chooses its mode: "policy", its own (finetuned) mode weights; "base",
    # the frozen pretrained base's (every RAM gate off), with the finetuned trajectories: RL
    # refines the trajectories, BC keeps the choice among them (BC policies ignore it)
    rl_modes: Literal["policy", "base"] = "policy"
    spacing: float = 0.0           # waypoint spacing (m); 0 = the one stored with the policy
    # the policies' waypoints x speed before the tracker: forward speed x speed, the same
    # turn rate (envs.sidewalk.pd_control), a diagnostic of speed against success;
    # references ignore it; a run with speed != 1 says it is not the policies as trained
    speed: float = 1.0
    image_size: int = 64           # camera of the references (a policy uses its own)
    batch: int = 2048              # worlds per jitted call (the suite is run in chunks)
    plots_per_task: int = 2        # top-down plots per controller and task
    videos: int = 0                # camera | top-down videos per controller and task
    # GPU kernels in a fixed order (XLA_FLAGS --xla_gpu_deterministic_ops=true, set before
    # the backend starts): the same policy gives the same episodes on every eval
    deterministic: bool = True


def presets() -> dict[str, EvalConfig]:
    base = EvalConfig()
    quick = dataclasses.replace(base, bench=NavBenchConfig(scenes=26, routes=1), image_size=32,
                                batch=104)
    tiny = dataclasses.replace(base, bench=NavBenchConfig(scenes=2, routes=1, steps=8),
                               tasks=("empty", "both"), references=("expert", "straight"),
                               image_size=16, batch=4, plots_per_task=1)
    return {"default": base, "quick": quick, "tiny": tiny}


# ------------------------------------------------------------------------------ the suite
def suite(bench: NavBenchConfig, tasks: tuple[str, ...] = TASKS) -> dict[str, np.ndarray]:
    """The episodes: ``scene, route, task [N]`` (task = index into ``TASKS``), ordered by
    scene, then route, then task, with their ``scene_key, route_key, rng [N, 2]``."""
    import jax

    idx = [task_index(t) for t in tasks]
    rows = [(s, r, t) for s in range(bench.scenes) for r in range(bench.routes) for t in idx]
    scene, route, task = (np.array(c, np.int32) for c in zip(*rows, strict=True))
    root = jax.random.PRNGKey(ROOT_SEED)
    k_scene = jax.vmap(lambda s: jax.random.fold_in(jax.random.fold_in(root, 0), s))(scene)
    k_route = jax.vmap(lambda k, r: jax.random.fold_in(jax.random.fold_in(k, 1), r))(
        k_scene, route)
    rng = jax.vmap(lambda k, t: jax.random.fold_in(jax.random.fold_in(k, 2), t))(k_route, task)
    return {"scene": scene, "route": route, "task": task, "scene_key": np.asarray(k_scene),
            "route_key": np.asarray(k_route), "rng": np.asarray(rng)}


def bench_env(robot: str = "wheeled", image_size: int = 64, history: int = 10,
              horizon: int = 10, split: str = "heldout", locomotion: str = "ideal",
              pedestrians: str = "scripted", goals: str = "final",
              train_styles: str = "narrow") -> EnvConfig:
    """The env of the suite: held-out split (or ``split``, drawn from ``train_styles``),
    evaluation mode, the given camera and action horizon (waypoints per action), the legged
    robots' ``locomotion``, the ``pedestrians`` model, the ``goals`` shown (``final`` or
    ``route``)."""
    return closed_loop.eval_env(image_size, history, horizon, robot=robot, split=split,
                                locomotion=locomotion, pedestrians=pedestrians,
                                route_goals=goals == "route", train_styles=train_styles)


def robot_locomotion(robot: str, mode: str) -> str:
    """What ``locomotion`` (``ideal | legged | auto``) means for ``robot``: the wheeled robot
    is always ideal; ``auto`` walks a legged robot if a walking policy ships for it."""
    if robot == "wheeled" or mode == "ideal":
        return "ideal"
    if mode == "auto":
        from envs.locomotion import shipped_policy

        return "legged" if shipped_policy(robot).is_file() else "ideal"
    return mode


def suite_name(bench: NavBenchConfig) -> str:
    """``VERSION`` (``-reactive`` with reactive pedestrians, ``-route`` with route goals),
    marked when the episodes are not the benchmark's held-out styles."""
    version = VERSION + ("-reactive" if bench.pedestrians == "reactive" else "") + (
        "-route" if bench.goals == "route" else "")
    return version if bench.split == "heldout" else f"{version} ({styles_words(bench)} styles)"


def styles_words(bench: NavBenchConfig) -> str:
    """``train``, ``wide train`` or ``mixed train``: the styles of a ``split=train`` suite."""
    return bench.split if bench.train_styles == "narrow" else f"{bench.train_styles} {bench.split}"


def layouts(env_cfg: EnvConfig, episodes: dict[str, np.ndarray]):
    """The suite's layouts ``[N]`` (no physics)."""
    import jax

    fn = jax.jit(jax.vmap(lambda ks, kr, t: scene.sample_layout(
        ks, env_cfg.scene, t, env_cfg.split, route_key=kr)))
    return fn(episodes["scene_key"], episodes["route_key"], episodes["task"])


def fingerprint(env_cfg: EnvConfig, episodes: dict[str, np.ndarray]) -> list[dict]:
    """Per episode: route length, crossing, active obstacles and pedestrians (pins the suite)."""
    import jax

    lay = jax.device_get(layouts(env_cfg, episodes))
    crossing = np.sign(lay.start[:, 1]) != np.sign(lay.goal[:, 1])
    return [{"scene": int(episodes["scene"][i]), "route": int(episodes["route"][i]),
             "task": TASKS[int(episodes["task"][i])],
             "path_len": round(float(lay.path_len[i]), 2), "crossing": bool(crossing[i]),
             "obstacles": int(lay.box_on[i].sum() + lay.round_on[i].sum()),
             "pedestrians": int(lay.ped_on[i].sum())} for i in range(len(episodes["scene"]))]


# ------------------------------------------------------------------------------ running
@dataclasses.dataclass(frozen=True)
class Driver:
    """What drives the robot: a reference (``kind`` = its name) or a policy (``bc`` | ``rl``)
    with its weights; the weights are an argument of the compiled suite function, so policies
    of one model config share one compile."""

    kind: str
    env_cfg: EnvConfig
    model: object = None           # ModelConfig of a policy
    spacing: float = 0.25
    goal: str = "both"
    sample: bool = False           # act with a draw from the mixture (EvalConfig.sample)
    weights: object = None         # {"params", "anchors"} of a policy
    cache: bool = True             # carry the past frames' features (same actions, faster)
    modes: str = "policy"          # an RL policy's mode weights (EvalConfig.rl_modes)
    speed: float = 1.0             # the policy's waypoints x speed (EvalConfig.speed)


def driver_controller(d: Driver, weights, sample=None):
    """The ``envs`` controller of ``d`` with ``weights`` (``d.weights`` or traced ones);
    ``sample``: ``d.sample``, or a traced bool that overrides it."""
    if d.kind in REFERENCES:
        return expert.CONTROLLERS[d.kind]
    return closed_loop.controller(d.kind, weights["params"], weights["anchors"], d.model,
                                  d.env_cfg, d.spacing, d.goal,
                                  d.sample if sample is None else sample, d.cache, d.modes,
                                  d.speed)


@functools.lru_cache(maxsize=16)
def _suite_fn(d: Driver, steps: int, record: bool):
    import jax

    env = SidewalkEnv(d.env_cfg)

    def chunk(weights, sample, ks, kr, t, rng):
        state = jax.vmap(env.reset_to)(ks, kr, t, rng)
        m, traj, final = rollout.episodes_from(env, driver_controller(d, weights, sample),
                                               state, steps, record=record)
        m["steps"] = final.info["steps"].astype(np.float32)
        m["path_len"] = final.info["layout"].path_len
        m["travelled"] = final.info["travelled"]
        return m, traj, final.info["layout"]

    return jax.jit(chunk)


def run_suite(driver: Driver, episodes: dict[str, np.ndarray], steps: int, batch: int,
              record: bool = False, progress=None):
    """Run every episode of ``episodes`` with ``driver``, ``batch`` worlds per call.

    Returns ``(metrics {name: [N]}, traj {xy, yaw, ped, done[, frame]: [T, N, ...]}, layouts)``.
    One compile per (driver kind, model, env, steps, batch): the last chunk (or a set of
    episodes smaller than ``batch``) is padded, so the program's shape, and with it each
    episode's outcome, does not depend on how many episodes run beside it (other batch
    sizes give other floating-point rounding, and closed-loop episodes amplify it). The
    weights and ``driver.sample`` are arguments (drawn and most likely actions share it).
    """
    import jax
    import jax.numpy as jp

    fn = _suite_fn(dataclasses.replace(driver, weights=None, sample=False), steps, record)
    sample = jp.asarray(driver.sample, bool)
    n = len(episodes["scene"])
    outs = []
    starts = range(0, n, batch)
    for s in (starts if progress is None else progress(starts, desc="episodes")):
        ix = np.minimum(np.arange(s, s + batch), n - 1)
        args = (episodes["scene_key"][ix], episodes["route_key"][ix], episodes["task"][ix],
                episodes["rng"][ix])
        m, traj, lay = jax.device_get(fn(driver.weights, sample, *args))
        keep = min(batch, n - s)
        outs.append((jax.tree.map(lambda a, k=keep: a[:k], m),
                     jax.tree.map(lambda a, k=keep: a[:, :k], traj),
                     jax.tree.map(lambda a, k=keep: a[:k], lay)))
    cat = lambda axis: lambda *xs: np.concatenate(xs, axis)
    metrics = jax.tree.map(cat(0), *[o[0] for o in outs])
    traj = jax.tree.map(cat(1), *[o[1] for o in outs])
    lay = jax.tree.map(cat(0), *[o[2] for o in outs])
    return metrics, traj, lay


# ------------------------------------------------------------------------------ statistics
def wilson(k: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a success rate ``k / n``."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def summarize(values: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per metric: ``mean, lo, hi, n``; SR and the fall rate by the Wilson interval, the
    others mean +- 1.96 SE (clipped to the metric's range)."""
    out = {}
    for k in METRICS:
        v = np.asarray(values[k], np.float64)
        n = len(v)
        mean = float(v.mean()) if n else math.nan
        if k in ("success", "fell"):
            lo, hi = wilson(float(v.sum()), n)
        else:   # a normal interval, clipped to the metric's range (CT >= 0, RC, SPL <= 1)
            half = 1.96 * float(v.std(ddof=1)) / math.sqrt(n) if n > 1 else 0.0
            lo, hi = max(mean - half, 0.0), mean + half
            hi = hi if k == "collisions" else min(hi, 1.0)
        out[k] = {"mean": mean, "lo": lo, "hi": hi, "n": n}
    return out


# ------------------------------------------------------------------------------ controllers
def policy_entries(specs: tuple[str, ...]) -> list[tuple[str, str]]:
    """``("label=path" | "path", ...)`` -> ``[(label, path)]`` with unique labels."""
    out = []
    for spec in specs:
        label, path = spec.split("=", 1) if "=" in spec and not pathlib.Path(spec).exists() \
            else ("", spec)
        if not pathlib.Path(path).exists():
            raise ConfigError(f"policy: {path} does not exist")
        p = pathlib.Path(path)
        label = label or (p.parent.name if p.is_file() else p.name)
        if label in [lbl for lbl, _ in out] or label in REFERENCES:
            raise ConfigError(f"policy: the label {label!r} is taken; name it with label=path")
        out.append((label, path))
    return out


def check_policy(path: str) -> None:
    """Refuse an unreadable policy before any run folder exists: an exported file is read
    (header, checksum), a run folder must have a finalised checkpoint with its config."""
    p = pathlib.Path(path)
    if p.is_dir() and (p / "checkpoints").is_dir():
        read_config(p / "checkpoints")
    elif p.is_file() or (p / "policy.msgpack").is_file():
        load_policy(p)
    else:
        raise CheckpointError(f"policy {path}: neither an exported policy file nor a run folder "
                              f"with checkpoints/")


def rl_modes_note(rl_modes: str) -> str:
    """The results header's words for ``EvalConfig.rl_modes``."""
    return (" (RL policies: the BC base's mode weights over their finetuned trajectories)"
            if rl_modes == "base" else "")


def speed_note(speed: float) -> str:
    """The results header's words for ``EvalConfig.speed``."""
    return (f", their waypoints x {speed:g} (forward speed x {speed:g}, the same turn rate; "
            f"a diagnostic, not the policies as trained)" if speed != 1.0 else "")


def load_driver(path: str, robot: str, goal: str, spacing: float, sample: bool = False,
                split: str = "heldout", locomotion: str = "ideal",
                pedestrians: str = "scripted", goals: str = "final",
                rl_modes: str = "policy", train_styles: str = "narrow") -> tuple[Driver, dict]:
    """``(driver, header)`` of a BC or RL policy, with an env matching its camera and horizon;
    ``rl_modes`` applies to an RL policy (``EvalConfig.rl_modes``), a BC policy ignores it."""
    import jax.numpy as jp

    params, anchors, model, header = load_any(path)
    env_cfg = bench_env(robot, model.image_size, model.context, model.horizon, split,
                        locomotion, pedestrians, goals, train_styles)
    weights = {"params": params, "anchors": jp.asarray(anchors)}
    return Driver(kind=header["kind"], env_cfg=env_cfg, model=model,
                  spacing=spacing or header["spacing"], goal=goal, sample=sample,
                  weights=weights, modes=rl_modes if header["kind"] == "rl" else "policy"), \
        header


def check(cfg: EvalConfig) -> None:
    """Every name in the config, checked before anything is built or compiled."""
    for t in cfg.tasks:
        if t not in TASKS:
            raise ConfigError(f"tasks: unknown task {t!r} (known: {', '.join(TASKS)})")
    for r in cfg.robots:
        if r not in ROBOTS:
            raise ConfigError(f"robots: unknown robot {r!r} (known: {', '.join(ROBOTS)})")
    for c in cfg.references:
        if c not in REFERENCES:
            raise ConfigError(f"references: unknown {c!r} (known: {', '.join(REFERENCES)})")
    if not cfg.policy and not cfg.references:
        raise ConfigError("nothing to evaluate: give --policy and/or references")
    if not (math.isfinite(cfg.speed) and cfg.speed > 0):
        raise ConfigError(f"speed: must be finite and > 0, got {cfg.speed}")
    if cfg.bench.train_styles != "narrow" and cfg.bench.split != "train":
        raise ConfigError(f"bench.train_styles={cfg.bench.train_styles} draws train styles: "
                          f"it needs bench.split=train (the held-out styles have no variants)")
    if min(cfg.bench.scenes, cfg.bench.routes, cfg.bench.steps, cfg.batch) < 1:
        raise ConfigError("bench.scenes, bench.routes, bench.steps and batch must be >= 1")
    if cfg.locomotion == "legged":
        from envs.locomotion import shipped_policy

        for r in cfg.robots:
            if r != "wheeled" and not shipped_policy(r).is_file():
                raise ConfigError(f"locomotion=legged: no walking policy ships for {r} "
                                  f"({shipped_policy(r)} not found); use locomotion=auto "
                                  f"(it slides the robots without one) or ideal")


# ------------------------------------------------------------------------------ reports
def rows_of(results: dict) -> list[dict]:
    """Flatten ``{controller: {robot: {task: summary}}}`` into CSV rows."""
    rows = []
    for ctrl, by_robot in results.items():
        for robot, by_task in by_robot.items():
            for task, summ in by_task.items():
                for k, s in summ.items():
                    rows.append({"controller": ctrl, "robot": robot, "task": task,
                                 "metric": LABELS[k], **s})
    return rows


def markdown(results: dict, header: str = "") -> str:
    """Per task a table of controllers x SR / RC / CT / SPL / falls, then an SR / CT
    overview."""
    lines = [header, ""] if header else []
    robots = sorted({r for by in results.values() for r in by})
    tasks = [t for t in TASKS if any(t in bt for by in results.values() for bt in by.values())]
    for robot in robots:
        for task in tasks:
            lines += [f"### {task} ({robot})", "",
                      "| controller | n | " + " | ".join(LABELS[m] for m in METRICS) + " |",
                      "|---|---|" + "---|" * len(METRICS)]
            for ctrl, by in results.items():
                s = by.get(robot, {}).get(task)
                if s is None:
                    continue
                cells = [f"{s[m]['mean']:.2f} [{s[m]['lo']:.2f}, {s[m]['hi']:.2f}]"
                         for m in METRICS]
                lines.append(f"| {ctrl} | {s['success']['n']} | " + " | ".join(cells) + " |")
            lines.append("")
        lines += [f"### overview ({robot}): SR / CT per task", "",
                  "| controller | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
        for ctrl, by in results.items():
            cells = []
            for task in tasks:
                s = by.get(robot, {}).get(task)
                cells.append("" if s is None else
                             f"{s['success']['mean']:.2f} / {s['collisions']['mean']:.2f}")
            lines.append(f"| {ctrl} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def sr_plot(path, results: dict, suite: str = VERSION) -> None:
    """Grouped bars: SR per task, one bar per controller, with the 95% interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = sorted({r for by in results.values() for r in by})[0]
    tasks = [t for t in TASKS if any(t in by.get(robot, {}) for by in results.values())]
    ctrls = list(results)
    w = 0.8 / max(len(ctrls), 1)
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(tasks), 3.2))
    for j, c in enumerate(ctrls):
        s = [results[c].get(robot, {}).get(t, {}).get("success") for t in tasks]
        mean = [x["mean"] if x else 0.0 for x in s]
        # clipped intervals can sit a rounding error inside the mean: bars need err >= 0
        err = [[max(x["mean"] - x["lo"], 0.0) if x else 0 for x in s],
               [max(x["hi"] - x["mean"], 0.0) if x else 0 for x in s]]
        ax.bar(np.arange(len(tasks)) + (j - (len(ctrls) - 1) / 2) * w, mean, w, yerr=err,
               capsize=2, label=c)
    ax.set_xticks(np.arange(len(tasks)), tasks)
    ax.set_ylim(0, 1)
    ax.set_ylabel("success rate")
    ax.set_title(f"{suite} ({robot})")
    ax.legend(fontsize=7, ncol=min(len(ctrls), 4))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------------------ s2e eval
def chunk_width(cfg: EvalConfig) -> int:
    """Worlds per jitted call: ``cfg.batch``, or the whole suite (every task) if smaller. Not
    the selected tasks' count: an episode's outcome is then the same whichever tasks run
    beside it (the chunk's shape is fixed; the padding of a smaller selection is wasted)."""
    return min(cfg.batch, cfg.bench.scenes * cfg.bench.routes * len(TASKS))


DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"


def deterministic_gpu(on: bool = True) -> str:
    """Add ``DETERMINISTIC_FLAG`` to ``XLA_FLAGS`` while no JAX backend has started (XLA reads
    the flags once, at the start). Returns ``"set"``, ``"given"`` (already in XLA_FLAGS),
    ``"off"`` or ``"late"`` (a backend already runs: warned on a GPU, harmless on a CPU,
    whose kernels repeat anyway)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if not on:
        return "off"
    if "xla_gpu_deterministic_ops" in flags:
        return "given"
    try:
        from jax._src import xla_bridge
        started = xla_bridge.backends_are_initialized()
    except (ImportError, AttributeError):   # a JAX without it: setting the flag is harmless
        started = False
    if started:
        import jax
        if jax.default_backend() == "gpu":
            warnings.warn(f"eval: the GPU backend started before the eval, so its kernels are "
                          f"not deterministic (episodes may differ between evals); start the "
                          f"process with XLA_FLAGS={DETERMINISTIC_FLAG}", stacklevel=2)
        return "late"
    os.environ["XLA_FLAGS"] = f"{flags} {DETERMINISTIC_FLAG}".strip()
    return "set"


def run(cfg: EvalConfig) -> dict:
    """``s2e eval``: every policy and reference on the suite -> tables, JSONL, plots."""
    check(cfg)
    deterministic_gpu(cfg.deterministic)
    entries = policy_entries(cfg.policy)
    for _, path in entries:
        check_policy(path)
    episodes = suite(cfg.bench, cfg.tasks)
    n = len(episodes["scene"])
    width = chunk_width(cfg)
    results: dict[str, dict[str, dict[str, dict]]] = {}
    with Run(cfg.out_dir, cfg.name, cfg) as run_, open(run_.path("episodes.jsonl"), "w") as ej:
        jobs = [(label, path, robot) for robot in cfg.robots
                for label, path in entries + [(r, None) for r in cfg.references]]
        for i, (label, path, robot) in enumerate(jobs):
            loco = robot_locomotion(robot, cfg.locomotion)
            if path is None:
                driver = Driver(kind=label, env_cfg=bench_env(
                    robot, cfg.image_size, split=cfg.bench.split, locomotion=loco,
                    pedestrians=cfg.bench.pedestrians, goals=cfg.bench.goals,
                    train_styles=cfg.bench.train_styles))
            else:
                driver, _ = load_driver(path, robot, cfg.goal, cfg.spacing, cfg.sample,
                                        cfg.bench.split, loco, cfg.bench.pedestrians,
                                        cfg.bench.goals, cfg.rl_modes,
                                        cfg.bench.train_styles)
                driver = dataclasses.replace(driver, speed=cfg.speed)
            print(f"[{i + 1}/{len(jobs)}] {label} ({driver.kind}) on {robot} ({loco}): "
                  f"{n} episodes")
            metrics, traj, lay = run_suite(driver, episodes, cfg.bench.steps, width,
                                           progress=progress)
            for j in range(n):
                ej.write(json.dumps({
                    "controller": label, "robot": robot, "locomotion": loco,
                    "suite": suite_name(cfg.bench),
                    "task": TASKS[int(episodes["task"][j])], "scene": int(episodes["scene"][j]),
                    "route": int(episodes["route"][j]),
                    **{k: float(v[j]) for k, v in metrics.items()}}) + "\n")
            by_task = results.setdefault(label, {}).setdefault(robot, {})
            for t in cfg.tasks:
                sel = episodes["task"] == TASKS.index(t)
                by_task[t] = summarize({k: metrics[k][sel] for k in METRICS})
                run_.log(i, {f"{robot}/{t}/{label}/{LABELS[k]}": v["mean"]
                             for k, v in by_task[t].items()})
                for q, j in enumerate(np.flatnonzero(sel)[:cfg.plots_per_task]):
                    _plot(viz, run_.path("topdown", f"{label}_{t}_{q}.png"), lay, traj, j,
                          f"{label} / {t} / scene {episodes['scene'][j]} route "
                          f"{episodes['route'][j]}: SR {metrics['success'][j]:.0f} "
                          f"CT {metrics['collisions'][j]:.0f}")
            if cfg.videos:
                _videos(cfg, run_, viz, driver, episodes, label)
        where = "held-out" if cfg.bench.split == "heldout" else (
            f"{styles_words(cfg.bench)}-style (not the benchmark's held-out)")
        head = (f"{suite_name(cfg.bench)}: {cfg.bench.scenes} {where} scenes x "
                f"{cfg.bench.routes} routes "
                f"per task, episodes of at most {cfg.bench.steps} steps "
                f"({cfg.bench.steps / 5:.0f} s at 5 Hz); policies act with "
                f"{'a draw from' if cfg.sample else 'the most likely trajectory of'} their "
                f"mixture{rl_modes_note(cfg.rl_modes)}{speed_note(cfg.speed)}. SR with its "
                f"Wilson 95% interval; RC, "
                f"CT, SPL: mean with a normal 95% interval.")
        table = markdown(results, head)
        run_.path("results.md").write_text(table)
        run_.path("results.json").write_text(json.dumps(
            {"suite": suite_name(cfg.bench), "config": dataclasses.asdict(cfg),
             "results": results}, indent=2))
        with open(run_.path("results.csv"), "w", newline="") as f:
            rows = rows_of(results)
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        sr_plot(run_.path("sr.png"), results, suite_name(cfg.bench))
        print(table)
        print(f"eval outputs: {run_.dir} (results.md/.csv/.json, episodes.jsonl, sr.png, "
              f"topdown/)")
    return results


def _plot(viz, path, lay, traj, j, title):
    import jax

    done = traj["done"][:, j]
    t = int(np.argmax(done)) + 1 if done.any() else done.shape[0]
    viz.topdown_png(path, jax.tree.map(lambda a: a[j], lay), traj["xy"][:t, j],
                    traj["ped"][:t, j], title=title)


def _videos(cfg, run_, viz, driver, episodes, label):
    """Re-run the first ``videos`` episodes of each task with frames recorded."""
    import jax

    pick = np.concatenate([np.flatnonzero(episodes["task"] == TASKS.index(t))[:cfg.videos]
                           for t in cfg.tasks])
    sub = {k: v[pick] for k, v in episodes.items()}
    _, traj, lay = run_suite(driver, sub, cfg.bench.steps, len(pick), record=True)
    for q, j in enumerate(pick):
        done = traj["done"][:, q]
        t = int(np.argmax(done)) + 1 if done.any() else done.shape[0]
        viz.rollout_video(run_.path("videos", f"{label}_{TASKS[episodes['task'][j]]}_"
                                              f"{episodes['scene'][j]}.mp4"),
                          jax.tree.map(lambda a, q=q: a[q], lay), traj["frame"][:t, q],
                          traj["xy"][:t, q], traj["yaw"][:t, q], traj["ped"][:t, q])


# ------------------------------------------------------------------------------ the pin
def pin_path() -> pathlib.Path:
    return pathlib.Path(assets_dir()) / f"{VERSION}.json"


def write_pin(path: str | pathlib.Path | None = None) -> pathlib.Path:
    """Write the suite's fingerprint (run after a deliberate change, with a new ``VERSION``)::

        python -c "from s2e_jax import evaluate; evaluate.write_pin()"
    """
    bench = NavBenchConfig()
    path = pathlib.Path(path or pin_path())
    body = {"suite": VERSION, "root_seed": ROOT_SEED, "scenes": bench.scenes,
            "routes": bench.routes, "tasks": list(TASKS), "split": "heldout",
            "episodes": fingerprint(bench_env(), suite(bench))}
    eps = body.pop("episodes")
    head = json.dumps(body)[:-1]
    path.write_text(head + ', "episodes": [\n' + ",\n".join(json.dumps(e) for e in eps)
                    + "\n]}\n")
    return path
