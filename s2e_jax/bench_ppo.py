"""``s2e bench ppo``: env-steps/s of the whole RAM-PPO iteration (rollout with camera +
GAE + update), compile time and memory per world, at several world counts and, for
data-parallel scaling, device counts (``devices=1,2,4``: worlds per device, efficiency
against the one-device row).

Starts from a randomly initialised policy of the chosen model (throughput does not depend
on the weights); one iteration = ``ppo.horizon`` env steps in every world. Model FLOPs of
the rollout's policy and of the update (forward and backward as traced, ``s2e_jax/flops.py``)
give each part's MFU against ``peak_tflops``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time

import jax

from s2e_jax import compile_cache, finetune, flops, ppo
from s2e_jax.config import ConfigError
from s2e_jax.finetune import FinetuneConfig
from s2e_jax.models.config import named
from s2e_jax.run import Run, progress


@dataclasses.dataclass(frozen=True)
class BenchPPOConfig:
    name: str = "bench-ppo"
    out_dir: str = "runs"
    model: str = "small"
    worlds: tuple[int, ...] = (1024, 4096, 8192)
    iterations: int = 3
    split_timing: bool = True        # also time the rollout + GAE alone (one more compile)
    peak_tflops: float = 989.0       # H100 SXM bf16 dense
    # data-parallel scaling: one row per (device count, worlds), worlds per device (weak
    # scaling: the iteration at n devices steps n x worlds); 0: every local device
    devices: tuple[int, ...] = (0,)
    # a jax.profiler trace of one timed iteration per row under this folder (with a Perfetto
    # JSON that experiments/profile_summary.py reads); "": none
    profile_dir: str = ""
    finetune: FinetuneConfig = FinetuneConfig(mode="ram")   # random init, RAM trains


def presets() -> dict[str, BenchPPOConfig]:
    base = BenchPPOConfig()
    tiny = dataclasses.replace(
        base, model="tiny", worlds=(4,), iterations=1,
        finetune=dataclasses.replace(base.finetune, ppo=dataclasses.replace(
            base.finetune.ppo, horizon=4, minibatch=8, epochs=1)))
    return {"default": base, "paper": dataclasses.replace(base, model="paper", worlds=(64, 256)),
            "tiny": tiny}


def _oom(e: Exception) -> bool:
    return "RESOURCE_EXHAUSTED" in str(e) or "out of memory" in str(e).lower()


def model_flops(fcfg, s, ts, env_state) -> dict:
    """Matmul + convolution FLOPs of one rollout (the policy; the env's own work is not
    counted) and of one update (every epoch and minibatch, backward included), traced on
    abstract shapes."""
    roll, (_, flat, _, (_, k_perm)) = jax.make_jaxpr(
        lambda t, e: finetune.rollout(fcfg, s, t, e), return_shape=True)(ts, env_state)
    return {"rollout_flops": flops.jaxpr_flops(roll.jaxpr),
            "update_flops": flops.count(lambda t, f, k: finetune.update(fcfg, s, t, f, k),
                                        ts, flat, k_perm)}


def measure(cfg: BenchPPOConfig, per_device: int, devices: int = 1) -> dict:
    """One row: the iteration (and, with ``split_timing``, the rollout + GAE alone) at
    ``per_device`` worlds on each of ``devices`` devices (worlds sharded, train state
    replicated); an out-of-memory compile or run gives a row with ``error``."""
    n = per_device * devices
    pc = cfg.finetune.ppo
    mb = ppo.minibatch_size(pc, n) if pc.minibatches > 0 else min(pc.minibatch, n * pc.horizon)
    fcfg = dataclasses.replace(cfg.finetune, scratch=True, model=named(cfg.model), envs=n,
                               ppo=dataclasses.replace(pc, minibatch=mb))
    row = {"model": cfg.model, "devices": devices, "worlds": n, "minibatch": mb,
           "updates_per_iteration": pc.epochs * (n * pc.horizon // mb),
           "device": jax.devices()[0].device_kind}
    t0 = time.perf_counter()
    s = finetune.Setup(fcfg)
    ts, env_state = jax.block_until_ready(
        finetune.place(fcfg, *finetune.init_state(fcfg, s), devices=devices))
    row["setup_s"] = time.perf_counter() - t0
    row["devices_used"] = len(env_state.obs["frames"].sharding.device_set)
    row.update(dtype=s.model_cfg.dtype, cache_frames=fcfg.cache_frames,
               static_mask=fcfg.static_mask, render_nearest=s.env_cfg.camera.render_nearest,
               attention=s.model_cfg.attention, cross_attention=s.model_cfg.cross_attention,
               attention_bias=s.model_cfg.attention_bias)
    row.update(model_flops(fcfg, s, ts, env_state))
    try:
        t0, h0 = time.perf_counter(), compile_cache.hits()
        fn = finetune.jit_iteration(fcfg, s, ts, env_state).lower(ts, env_state).compile()
        row["compile_s"] = time.perf_counter() - t0
        # a persistent-cache hit makes compile_s a load, not a compile
        row["compile_cache_hit"] = compile_cache.hits() > h0
        mem = fn.memory_analysis()
        if mem is not None:
            row["temp_bytes_per_world"] = mem.temp_size_in_bytes / n
        # a partial row as soon as it is known (a time box that ends the run keeps it)
        print(json.dumps({**row, "stage": "compiled"}), flush=True)
        ts, env_state, m = fn(ts, env_state)
        jax.block_until_ready(m)
        t0 = time.perf_counter()
        for _ in range(cfg.iterations):
            ts, env_state, m = fn(ts, env_state)
        jax.block_until_ready(m)
        dt = (time.perf_counter() - t0) / cfg.iterations
        if cfg.profile_dir:
            ts, env_state, m = trace_once(
                pathlib.Path(cfg.profile_dir) / f"worlds-{n}-devices-{devices}",
                "iteration.hlo.txt", fn, ts, env_state)
        if cfg.split_timing:
            roll = jax.jit(lambda t, e: finetune.rollout(fcfg, s, t, e)[:3])
            jax.block_until_ready(roll(ts, env_state))
            t0 = time.perf_counter()
            for _ in range(cfg.iterations):
                out = roll(ts, env_state)
            jax.block_until_ready(out)
            del out
            row["rollout_s"] = (time.perf_counter() - t0) / cfg.iterations
            row["update_s"] = dt - row["rollout_s"]
            for part in ("rollout", "update"):
                row[f"{part}_mfu"] = (row[f"{part}_flops"] / row[f"{part}_s"]
                                      / (cfg.peak_tflops * 1e12))
    except Exception as e:   # XlaRuntimeError, a JaxRuntimeError in newer jax
        if not _oom(e):
            raise
        jax.clear_caches()
        return {**row, "error": "out of memory"}
    row.update(env_steps_per_s=n * pc.horizon / dt, seconds_per_iteration=dt)
    stats = jax.devices()[0].memory_stats() or {}
    if "peak_bytes_in_use" in stats:    # the first device's peak, its worlds' share
        row["peak_mem_bytes_per_world"] = stats["peak_bytes_in_use"] / per_device
    return row


def trace_once(where: pathlib.Path, hlo_name: str, compiled, *args):
    """One call of ``compiled(*args)`` under a ``jax.profiler`` trace (with a Perfetto JSON)
    into ``where``, beside the optimised HLO as ``hlo_name`` (profile_summary.py names each
    op's source from it) -> the call's outputs."""
    where.mkdir(parents=True, exist_ok=True)
    (where / hlo_name).write_text(compiled.as_text())
    with jax.profiler.trace(str(where), create_perfetto_trace=True):
        out = compiled(*args)
        jax.block_until_ready(out)
    return out


def device_counts(devices: tuple[int, ...]) -> list[int]:
    """The ``devices`` option resolved (0: every local device), each checked."""
    have = jax.local_device_count()
    out = [d or have for d in devices]
    bad = [d for d in out if not 1 <= d <= have]
    if bad:
        raise ConfigError(f"devices={bad}: this host has {have} local devices")
    return out


def with_scaling(rows: list[dict], key: str) -> list[dict]:
    """Adds ``scaling_efficiency`` = rate(n devices) / (n x rate(1 device)) of ``key`` to the
    rows that have a one-device row of the same per-device size."""
    base = {r["per_device"]: r[key] for r in rows if r.get("devices") == 1 and key in r}
    for r in rows:
        if key in r and r["per_device"] in base:
            r["scaling_efficiency"] = r[key] / (r["devices"] * base[r["per_device"]])
    return rows


def run(cfg: BenchPPOConfig) -> list[dict]:
    rows = []
    grid = [(d, w) for d in device_counts(cfg.devices) for w in cfg.worlds]
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        for i, (d, w) in enumerate(progress(grid, desc="bench ppo")):
            row = {**measure(cfg, w, d), "per_device": w}
            rows.append(row)
            with_scaling(rows, "env_steps_per_s")
            run_.log(i, {f"bench/{k}": v for k, v in row.items()
                         if isinstance(v, (int, float))})
            print(json.dumps(row), flush=True)
        run_.path("bench_ppo.json").write_text(json.dumps(rows, indent=2))
    return rows
