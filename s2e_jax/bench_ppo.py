"""``s2e bench ppo``: env-steps/s of the whole RAM-PPO iteration (rollout with camera +
GAE + update), compile time and memory per world, at several world counts.

Starts from a randomly initialised policy of the chosen model (throughput does not depend
on the weights); one iteration = ``ppo.horizon`` env steps in every world. Model FLOPs of
the rollout's policy and of the update (forward and backward as traced, ``s2e_jax/flops.py``)
give each part's MFU against ``peak_tflops``.
"""

from __future__ import annotations

import dataclasses
import json
import time

import jax

from s2e_jax.finetune import FinetuneConfig
from s2e_jax.models.config import named


@dataclasses.dataclass(frozen=True)
class BenchPPOConfig:
    name: str = "bench-ppo"
    out_dir: str = "runs"
    model: str = "small"
    worlds: tuple[int, ...] = (1024, 4096, 8192)
    iterations: int = 3
    split_timing: bool = True        # also time the rollout + GAE alone (one more compile)
    peak_tflops: float = 989.0       # H100 SXM bf16 dense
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
    from s2e_jax import finetune, flops

    roll = lambda t, e: finetune.rollout(fcfg, s, t, e)   # noqa: E731
    flat, k_perm = (lambda o: (o[1], o[3][1]))(jax.eval_shape(roll, ts, env_state))
    return {"rollout_flops": flops.count(roll, ts, env_state),
            "update_flops": flops.count(lambda t, f, k: finetune.update(fcfg, s, t, f, k),
                                        ts, flat, k_perm)}


def measure(cfg: BenchPPOConfig, n: int) -> dict:
    """One row: the iteration (and, with ``split_timing``, the rollout + GAE alone) at ``n``
    worlds; an out-of-memory compile or run gives a row with ``error``."""
    from s2e_jax import finetune, ppo

    pc = cfg.finetune.ppo
    mb = ppo.minibatch_size(pc, n) if pc.minibatches > 0 else min(pc.minibatch, n * pc.horizon)
    fcfg = dataclasses.replace(cfg.finetune, scratch=True, model=named(cfg.model), envs=n,
                               ppo=dataclasses.replace(pc, minibatch=mb))
    row = {"model": cfg.model, "worlds": n, "minibatch": mb,
           "updates_per_iteration": pc.epochs * (n * pc.horizon // mb),
           "device": jax.devices()[0].device_kind}
    t0 = time.perf_counter()
    s = finetune.Setup(fcfg)
    ts, env_state = jax.block_until_ready(finetune.init_state(fcfg, s))
    row["setup_s"] = time.perf_counter() - t0
    row.update(dtype=s.model_cfg.dtype, cache_frames=fcfg.cache_frames)
    row.update(model_flops(fcfg, s, ts, env_state))
    try:
        t0 = time.perf_counter()
        fn = jax.jit(lambda t, e: finetune.iteration(fcfg, s, t, e)).lower(
            ts, env_state).compile()
        row["compile_s"] = time.perf_counter() - t0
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
    if "peak_bytes_in_use" in stats:
        row["peak_mem_bytes_per_world"] = stats["peak_bytes_in_use"] / n
    return row


def run(cfg: BenchPPOConfig) -> list[dict]:
    from s2e_jax.run import Run, progress

    rows = []
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        for n in progress(cfg.worlds, desc="bench ppo"):
            row = measure(cfg, n)
            rows.append(row)
            run_.log(n, {f"bench/{k}": v for k, v in row.items()
                         if isinstance(v, (int, float))})
            print(json.dumps(row), flush=True)
        run_.path("bench_ppo.json").write_text(json.dumps(rows, indent=2))
    return rows
