"""AGDM pretraining: one jitted step, AdamW + cosine schedule, checkpoints, exact resume.

    s2e pretrain --preset small data.sources=data/sim           # a run folder in runs/
    s2e pretrain resume=runs/pretrain-<stamp>                    # continue from its checkpoint

The loader's ``context``/``horizon`` follow the model config (one source of truth). Anchors
are read from ``anchors`` (default ``<first source>/anchors-<M>.npz``) or computed from the
shards' index and saved there when missing.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import pathlib
import time
from typing import Any, ClassVar

import jax
import jax.numpy as jp
import numpy as np
import optax
from flax import struct
from jax.experimental import multihost_utils

from s2e_jax import augment, losses
from s2e_jax.checkpoint import load_policy
from s2e_jax.config import ConfigError
from s2e_jax.data import anchors as anchors_lib
from s2e_jax.data.loader import LoaderConfig, make_loader
from s2e_jax.loop import HostLoop, due
from s2e_jax.models.config import GoalMode, ModelConfig, check, named
from s2e_jax.models.policy import (
    PRETRAINED,
    S2EPolicy,
    frozen_mask,
    pretrained_encoder,
    sample_goal_mode,
    with_encoder,
)
from s2e_jax.parallel import (
    DISTRIBUTED_MOVED,
    DistributedConfig,
    data_mesh,
    device_batch,
    gathered,
    shardings,
    start_distributed,
    sync,
    synced,
)
from s2e_jax.restore import ANCHORS_FILE, load_any
from s2e_jax.run import RunResult, free_compiled


@dataclasses.dataclass(frozen=True)
class PretrainConfig:
    MOVED: ClassVar[dict[str, str]] = DISTRIBUTED_MOVED   # config.json of older runs

    name: str = "pretrain"
    out_dir: str = "runs"
    model: ModelConfig = named("small")
    data: LoaderConfig = LoaderConfig(sources=("data/sim",), batch_size=256)
    eval_sources: tuple[str, ...] = ()    # held-out shards; () evaluates on the train sources
    anchors: str = ""
    # start from an exported BC policy (S2E-SFT); its model config and anchors are used
    init: str = ""
    steps: int = 20_000
    lr: float = 2e-4
    warmup: int = 500
    weight_decay: float = 0.05
    grad_clip: float = 1.0
    # a step whose gradients are not finite is skipped (params and optimizer state kept) and
    # counted (train/skipped_steps); this many in a row stop the run (FloatingPointError)
    max_bad_steps: int = 10
    # photometric augmentation strength in [0, 1] (s2e_jax/augment.py): one random colour
    # transform per sample on its frames and goal image; 0: off (the rng stream is unchanged)
    color_jitter: float = 0.0
    # weight of the mode cross-entropy in the training loss (1: the paper's AGDM loss); the
    # eval loss stays unweighted, so runs compare
    cls_weight: float = 1.0
    # gradient accumulation: each step's batch runs as this many microbatches (every K-th
    # sample), their gradients averaged before the one AdamW step: the same step (the loss is
    # a mean over samples) with 1/K of the activation memory and the compile of a 1/K batch
    accum_steps: int = 1
    log_every: int = 50
    eval_every: int = 1000
    eval_batches: int = 8
    checkpoint_every: int = 1000
    keep: int = 3
    keep_every: int = 0                   # also keep every K-th step (0: off)
    seed: int = 0
    resume: str = ""                      # a run folder to continue
    # stop (eval + checkpoint) once the run's wall clock (setup and compile included) passes
    # this; 0: off
    max_minutes: float = 0.0
    distributed: DistributedConfig = DistributedConfig()


def presets() -> dict[str, PretrainConfig]:
    base = PretrainConfig()
    # the `small` family trains on the sim datasets: their 64x64 frames live on the device
    # and 8 grain workers: on the H100 machine (16 CPUs) 0 workers fed 3.2k samples/s to a
    # step that takes 12.6k/s; 8 workers 31k/s (BENCHMARKS.md, 2026-12-13; since 2026-12-24
    # the index mode batches before it iterates: 19-20k samples/s with 0 workers on the
    # 2-core CPU, 26-30k with 2)
    # goals up to 250 steps ahead (clipped to the trajectory's end, the collected episode's
    # goal): NavBench-MJX routes put the goal 10-30 m away, while offsets of 5-40 steps gave
    # goals at 4.7 m median, 8.8 m p90 (CPU expert data; RESULTS.md)
    sim = dataclasses.replace(base, data=dataclasses.replace(base.data, frames="index",
                                                             workers=8, goal_max=250))
    single = dataclasses.replace(base.model, variant="single", num_anchors=1)
    return {
        "small": sim,                                                      # S2E-BC
        "bc-single": dataclasses.replace(sim, name="pretrain-single", model=single),
        "discrete": dataclasses.replace(sim, name="pretrain-discrete",
                                        model=dataclasses.replace(base.model,
                                                                  variant="discrete")),
        "paper": dataclasses.replace(base, model=named("paper"), steps=200_000),
        "tiny": dataclasses.replace(
            base, model=named("tiny"), data=LoaderConfig(sources=("data/sim",), batch_size=4,
                                                         threads=2),
            steps=6, warmup=2, log_every=2, eval_every=3, eval_batches=1, checkpoint_every=3),
    }


@struct.dataclass
class TrainState:
    step: jax.Array
    params: Any
    opt_state: Any
    rng: jax.Array


def schedule(cfg: PretrainConfig) -> optax.Schedule:
    """Linear warmup to ``lr``, cosine decay to 1% of it at ``steps``."""
    return optax.warmup_cosine_decay_schedule(0.0, cfg.lr, max(cfg.warmup, 1),
                                              max(cfg.steps, cfg.warmup + 1), cfg.lr * 0.01)


def optimizer(cfg: PretrainConfig) -> optax.GradientTransformation:
    """Clip, AdamW; a frozen pretrained encoder's leaves (:func:`frozen_mask`) get a zero
    update (weight decay included); all of it skipped on non-finite gradients
    (``optax.apply_if_finite``: zero update, inner state kept, counted)."""
    opt = [optax.clip_by_global_norm(cfg.grad_clip),
           optax.adamw(schedule(cfg), weight_decay=cfg.weight_decay)]
    if cfg.model.encoder in PRETRAINED:
        opt.append(optax.masked(optax.set_to_zero(), lambda p: frozen_mask(p, cfg.model)))
    return optax.apply_if_finite(optax.chain(*opt), max_consecutive_errors=cfg.max_bad_steps)


def dummy_obs(m: ModelConfig, batch: int = 1) -> dict:
    s = m.image_size
    return dict(frames=jp.zeros((batch, m.context + 1, s, s, 3), jp.uint8),
                goal_point=jp.zeros((batch, 2)), goal_image=jp.zeros((batch, s, s, 3), jp.uint8))


def init_state(cfg: PretrainConfig, anchors: jax.Array, encoder: dict | str | None = "load"
               ) -> TrainState:
    """Fresh parameters. A pretrained visual encoder (``model.encoder=efficientnet_lite0``)
    takes the parameters ``encoder``: by default read from ``model.encoder_weights`` (and
    checked) before anything compiles; None keeps the random init (the parameters come from
    an ``init`` policy)."""
    if isinstance(encoder, str):
        encoder = pretrained_encoder(cfg.model)
    model = S2EPolicy(cfg.model)
    k_init, k_run = jax.random.split(jax.random.PRNGKey(cfg.seed))
    init = jax.jit(model.init)
    params = init(k_init, dummy_obs(cfg.model), anchors, jp.array([int(GoalMode.BOTH)]))["params"]
    params = with_encoder(params, encoder)
    return TrainState(step=jp.zeros((), jp.int32), params=params,
                      opt_state=optimizer(cfg).init(params), rng=k_run)


def train_step(cfg: PretrainConfig, state: TrainState, batch: dict, anchors: jax.Array):
    """One AdamW step on the AGDM loss -> ``(state, metrics)``."""
    model = S2EPolicy(cfg.model)
    rng, k_goal = jax.random.split(state.rng)
    goal_mode = sample_goal_mode(k_goal, batch["waypoints"].shape[0], cfg.model.goal_mask_probs)
    if cfg.color_jitter > 0:
        rng, k_aug = jax.random.split(rng)
        batch = augment.augment_batch(k_aug, batch, cfg.color_jitter)

    def loss_fn(params, b, mode):
        out = model.apply({"params": params}, b, anchors, mode, train=True)
        return losses.agdm_loss(out, b, anchors, cfg.model.variant, cfg.cls_weight)

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
    k = cfg.accum_steps
    if k == 1:
        (_, metrics), grads = grad_fn(state.params, batch, goal_mode)
    else:
        # microbatch j = samples j, j + k, ...: [B] -> [B / k, k] keeps a batch sharded over
        # devices in place (each device's rows stay its own), then the k axis leads the scan
        micro = jax.tree.map(lambda x: x.reshape((x.shape[0] // k, k) + x.shape[1:])
                             .swapaxes(0, 1), (batch, goal_mode))

        def body(acc, mb):
            (_, m), g = grad_fn(state.params, *mb)
            return jax.tree.map(jp.add, acc, (g, m)), None

        (_, m_shape), g_shape = jax.eval_shape(grad_fn, state.params,
                                               *jax.tree.map(lambda x: x[0], micro))
        zeros = jax.tree.map(lambda x: jp.zeros(x.shape, x.dtype), (g_shape, m_shape))
        (grads, metrics), _ = jax.lax.scan(body, zeros, micro)
        grads, metrics = jax.tree.map(lambda x: x / k, (grads, metrics))
    updates, opt_state = optimizer(cfg).update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    metrics["train/grad_norm"] = optax.tree_utils.tree_norm(grads)
    metrics["train/skipped_steps"] = opt_state.total_notfinite
    metrics["train/bad_in_a_row"] = opt_state.notfinite_count
    return TrainState(step=state.step + 1, params=params, opt_state=opt_state, rng=rng), metrics


def eval_step(cfg: PretrainConfig, params, batch: dict, anchors: jax.Array):
    """Predictions with both goals given -> (trajectories [B, M, T, 2], probs [B, M], loss)."""
    model = S2EPolicy(cfg.model)
    mode = jp.full((batch["waypoints"].shape[0],), int(GoalMode.BOTH))
    out = model.apply({"params": params}, batch, anchors, mode)
    loss, _ = losses.agdm_loss(out, batch, anchors, cfg.model.variant)
    traj, probs = losses.predicted_trajectories(out, anchors, cfg.model.variant)
    return traj, probs, loss


def loader_states(loader) -> dict:
    """The loader state a checkpoint keeps: this process's, or with several processes every
    process's (each reads its own share of the stream; process 0 writes the JSON)."""
    states = gathered(json.dumps(loader.get_state()))
    return json.loads(states[0]) if len(states) == 1 else {
        "processes": [json.loads(x) for x in states]}


def own_loader_state(state: dict, step: int) -> dict:
    """This process's entry of a :func:`loader_states` dict."""
    if "processes" not in state:
        return state
    states, n = state["processes"], jax.process_count()
    if len(states) != n:
        raise ValueError(f"checkpoint step {step}: the loader state was saved by {len(states)} "
                         f"processes; this run has {n} (resume with the same process count)")
    return states[jax.process_index()]


def _check_table_fits(loader) -> None:
    """data.frames=index keeps every frame on each device: refuse when that cannot fit."""
    h, w = loader.image_size
    need = loader.num_frames * h * w * 3
    limit = (jax.local_devices()[0].memory_stats() or {}).get("bytes_limit")
    if limit and need > 0.5 * limit:
        raise ConfigError(f"data.frames=index: the frame table needs {need / 2**30:.1f} GiB "
                          f"per device, more than half of its {limit / 2**30:.1f} GiB; use "
                          f"data.frames=decode")


def load_anchors(cfg: PretrainConfig) -> np.ndarray:
    m = cfg.model.num_anchors
    where, path = anchors_lib.resolve(cfg.anchors, cfg.init, cfg.data.sources, m)
    if where == "init":
        return np.asarray(load_any(path)[1])
    path = pathlib.Path(path)
    if cfg.anchors and not path.is_file():
        raise ConfigError(f"anchors: file not found: {path}")
    # several processes: process 0 runs K-means and writes the file, the others wait for it
    if not path.is_file() and jax.process_index() == 0:
        anchors_lib.run(anchors_lib.AnchorConfig(sources=cfg.data.sources, num_anchors=m,
                                                 horizon=cfg.model.horizon, out=str(path)))
    if jax.process_count() > 1:   # a barrier without collectives: K-means may take minutes
        sync(f"anchors {path}")
    try:
        end = anchors_lib.load(path)["end"]
    except ValueError as e:
        raise ConfigError(f"anchors: {e}") from None
    if end.shape != (m, 2):
        raise ConfigError(f"anchors: {path} holds {end.shape[0]} anchors but "
                          f"model.num_anchors={m}")
    return end


def _with_init_model(cfg: PretrainConfig) -> PretrainConfig:
    """The model config of the ``init`` policy (it must be a BC export)."""
    _, _, model, header = load_any(cfg.init)
    if header["kind"] != "bc":
        raise ConfigError(f"init: {cfg.init} is a {header['kind']!r} policy; BC finetuning "
                          f"starts from a BC (pretraining) export")
    if model != cfg.model:
        print(f"init: using the model config of {cfg.init}")
    return dataclasses.replace(cfg, model=model)


def _loader_cfg(cfg: PretrainConfig, sources: tuple[str, ...], seed: int) -> LoaderConfig:
    return dataclasses.replace(cfg.data, sources=sources, context=cfg.model.context,
                               horizon=cfg.model.horizon, seed=seed)


def _local_rows(x: jax.Array) -> np.ndarray:
    """This process's rows of a batch-sharded array, in order (all rows with one process)."""
    if x.is_fully_addressable:
        return np.asarray(x)
    shards = {s.index[0].start or 0: s for s in x.addressable_shards}   # replicas: one each
    return np.concatenate([np.asarray(shards[k].data) for k in sorted(shards)])


def _all_rows(x: np.ndarray) -> np.ndarray:
    """Every process's rows of ``x``, concatenated in process order."""
    if jax.process_count() == 1:
        return x
    sync("all_rows")
    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def evaluate(cfg, params, loader, anchors, eval_fn, batches: int,
             sharding=None, table=None, start: dict | None = None) -> dict[str, float]:
    """minADE / minFDE (m), mAP, loss and mode scores over ``batches`` batches of ``loader``.

    ``start``: a ``loader.get_state()`` to rewind to first, so that every eval of a run scores
    the same samples (its metrics then move with the policy, not with the draw).
    """
    if start is not None:
        loader.set_state(start)
    ade, fde, loss, trajs, probs, gts, scales = [], [], [], [], [], [], []
    for _ in range(batches):
        b = next(loader)
        traj, prob, l_ = eval_fn(params, device_batch(b, sharding, table), anchors)
        traj, prob, l_ = _local_rows(traj), _local_rows(prob), float(l_)
        a, f = losses.min_ade_fde(jp.asarray(traj), jp.asarray(prob), jp.asarray(b["waypoints"]))
        ade.append(np.asarray(a) * b["spacing"])
        fde.append(np.asarray(f) * b["spacing"])
        loss.append(float(l_))
        trajs.append(traj)
        probs.append(prob)
        gts.append(b["waypoints"])
        scales.append(b["velocity_scale"])
    # with several processes each evaluated its share: every process scores them all
    ade, fde, trajs, probs, gts, scales = (_all_rows(np.concatenate(x)) for x in
                                           (ade, fde, trajs, probs, gts, scales))
    m_ap = losses.mean_average_precision(trajs, probs, gts)
    modes = losses.mode_scores(probs, np.asarray(anchors), gts, scales)
    return {"eval/min_ade_m": float(ade.mean()), "eval/min_fde_m": float(fde.mean()),
            "eval/map": m_ap,
            "eval/loss": float(np.mean(loss)), **{f"eval/{k}": v for k, v in modes.items()}}


# where the loop's main thread spends a step, logged per step as ``host/<phase>_ms``:
# waiting for the loader's next batch, putting it on the devices (and gathering its frames),
# dispatching the step (asynchronous: it returns before the device finishes, unless the
# device is behind), and waiting for the step's metrics at a log step (the device's backlog)
HOST_PHASES = ("loader", "put", "dispatch", "sync")


def run(cfg: PretrainConfig) -> RunResult:
    """``s2e pretrain`` -> the run folder and its last metrics."""

    free_compiled()                  # lower as a fresh process does (its cache entries)
    t0 = time.monotonic()            # wall_s / max_minutes: the whole run, setup included
    if cfg.init:
        cfg = _with_init_model(cfg)
    check(cfg.model)
    # a pretrained encoder's weights, read and checked before anything compiles (an init
    # policy brings its own; a resumed checkpoint replaces them)
    encoder = None if cfg.init else pretrained_encoder(cfg.model)
    if not 0.0 <= cfg.color_jitter <= 1.0:
        raise ConfigError(f"color_jitter={cfg.color_jitter} must lie in [0, 1]")
    if not cfg.cls_weight > 0.0:
        raise ConfigError(f"cls_weight={cfg.cls_weight} must be > 0")
    start_distributed(cfg.distributed)
    if cfg.accum_steps < 1:
        raise ConfigError(f"accum_steps={cfg.accum_steps} must be >= 1")
    if cfg.data.batch_size % (jax.device_count() * cfg.accum_steps):
        raise ConfigError(f"data.batch_size={cfg.data.batch_size} must be a multiple of the "
                          f"{jax.device_count()} devices x accum_steps={cfg.accum_steps}")
    if not cfg.data.sources:
        raise ConfigError("data.sources: give at least one shard folder")
    loader = make_loader(_loader_cfg(cfg, cfg.data.sources, cfg.data.seed))
    if loader.image_size != (cfg.model.image_size, cfg.model.image_size):
        raise ConfigError(f"model.image_size={cfg.model.image_size} but the frames in "
                          f"{cfg.data.sources} are {loader.image_size}")
    eval_loader = make_loader(_loader_cfg(cfg, cfg.eval_sources or cfg.data.sources,
                                          cfg.data.seed + 1))
    eval_start = eval_loader.get_state()   # every eval scores these same samples
    marks = [(None, t0), ("loaders", time.monotonic())]   # setup phases: the first row's
    anchors = jp.asarray(load_anchors(cfg))
    marks.append(("anchors", time.monotonic()))
    with HostLoop(cfg, "pretrain", "step", keep_every=cfg.keep_every or None) as loop:
        batch_sh, repl = shardings(data_mesh())
        state = init_state(cfg, anchors, encoder)
        if cfg.init:
            tree, _ = load_policy(cfg.init, target={"params": state.params, "anchors": anchors})
            state = state.replace(params=tree["params"])
        state = jax.device_put(state, repl)
        anchors = jax.device_put(anchors, repl)
        restored = loop.restore(state)
        if restored is not None:
            state = restored.state
            if restored.data_state:
                loader.set_state(own_loader_state(restored.data_state, restored.step))
        loop.confirm()
        if loop.run.primary:   # restore.restore_run reads a run's anchors from here
            np.save(loop.run.path(ANCHORS_FILE), np.asarray(jax.device_get(anchors)))
        marks.append(("init", time.monotonic()))
        table = eval_table = None
        if cfg.data.frames == "index":      # every frame on the device once, gathered per batch
            _check_table_fits(loader)
            table = jax.device_put(loader.frame_table(), repl)
            eval_table = table if not cfg.eval_sources else jax.device_put(
                eval_loader.frame_table(), repl)
        step_fn = synced(jax.jit(lambda s, b, a: train_step(cfg, s, b, a), donate_argnums=0),
                         "pretrain/step")
        eval_fn = synced(jax.jit(lambda p, b, a: eval_step(cfg, p, b, a)), "pretrain/eval")
        start = int(state.step)
        marks.append(("frame_table", time.monotonic()))
        setup = {f"setup/{name}_s": t - t_prev
                 for (_, t_prev), (name, t) in itertools.pairwise(marks)}
        setup["setup/before_first_step_s"] = marks[-1][1] - t0
        last: dict[str, float] = {}
        t_log = time.monotonic()
        last_logged = start
        host = dict.fromkeys(HOST_PHASES, 0.0)   # the main thread's seconds per phase
        for step in loop.steps(start, cfg.steps):
            # the step counter stays on the host: no per-step sync, the loader runs ahead
            t_a = time.perf_counter()
            batch = next(loader)
            t_b = time.perf_counter()
            batch = device_batch(batch, batch_sh, table)
            t_c = time.perf_counter()
            state, metrics = step_fn(state, batch, anchors)
            t_d = time.perf_counter()
            host["loader"] += t_b - t_a
            host["put"] += t_c - t_b
            host["dispatch"] += t_d - t_c
            # several processes: every one stops at the same step, agreed at log steps
            why = loop.stop_reason(time.monotonic() - t0, agree=due(step, cfg.log_every))
            final = step == cfg.steps or bool(why)
            if due(step, cfg.log_every, final):
                t_e = time.perf_counter()
                metrics = jax.device_get(metrics)
                host["sync"] += time.perf_counter() - t_e
                now = time.monotonic()
                metrics["wall_s"] = now - t0
                metrics["samples_per_s"] = ((step - last_logged) * cfg.data.batch_size
                                            / max(now - t_log, 1e-9))
                metrics.update({f"host/{k}_ms": 1e3 * v / (step - last_logged)
                                for k, v in host.items()})
                host = dict.fromkeys(HOST_PHASES, 0.0)
                t_log, last_logged = now, step
                if setup:     # the first row: where the time before the loop went
                    metrics.update(setup, **{"setup/first_step_s": now - marks[-1][1]})
                    setup = {}
                last = loop.log(step, metrics)
                if last["train/bad_in_a_row"] >= cfg.max_bad_steps:
                    raise FloatingPointError(
                        f"{int(last['train/bad_in_a_row'])} steps in a row with non-finite "
                        f"gradients at step {step} (max_bad_steps={cfg.max_bad_steps}); last "
                        f"checkpoint: step {loop.ckpt.latest_step()} in "
                        f"{loop.run.checkpoint_dir}")
            if due(step, cfg.eval_every, final):
                last.update(loop.log(step, evaluate(cfg, state.params, eval_loader, anchors,
                                                    eval_fn, cfg.eval_batches, batch_sh,
                                                    eval_table, eval_start)))
            if due(step, cfg.checkpoint_every, final):
                loop.save(step, state, data_state=loader_states(loader))
            if why:
                lr = float(schedule(cfg)(step)) / cfg.lr
                print(f"pretrain: {why} at step {step} of {cfg.steps}; checkpoint saved"
                      + (f" (the cosine schedule stopped at lr = {lr:.2f} x peak: set steps= to"
                         f" what the time box fits for an annealed policy)" if lr > 0.1 else ""))
                break
        return loop.result(last)
