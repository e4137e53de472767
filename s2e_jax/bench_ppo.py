"""``s2e bench ppo``: env-steps/s of the whole RAM-PPO iteration (rollout with camera +
GAE + update), compile time and memory per world, at several world counts.

Starts from a randomly initialised policy of the chosen model (throughput does not depend
on the weights); one iteration = ``ppo.horizon`` env steps in every world.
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
    finetune: FinetuneConfig = FinetuneConfig(mode="ram")   # random init, RAM trains


def presets() -> dict[str, BenchPPOConfig]:
    base = BenchPPOConfig()
    tiny = dataclasses.replace(
        base, model="tiny", worlds=(4,), iterations=1,
        finetune=dataclasses.replace(base.finetune, ppo=dataclasses.replace(
            base.finetune.ppo, horizon=4, minibatch=8, epochs=1)))
    return {"default": base, "paper": dataclasses.replace(base, model="paper", worlds=(64, 256)),
            "tiny": tiny}


def measure(cfg: BenchPPOConfig, n: int) -> dict:
    from s2e_jax import finetune

    mb = min(cfg.finetune.ppo.minibatch, n * cfg.finetune.ppo.horizon)
    fcfg = dataclasses.replace(cfg.finetune, scratch=True, model=named(cfg.model), envs=n,
                               ppo=dataclasses.replace(cfg.finetune.ppo, minibatch=mb))
    s = finetune.Setup(fcfg)
    ts, env_state = finetune.init_state(fcfg, s)
    fn = jax.jit(lambda t, e: finetune.iteration(fcfg, s, t, e))
    t0 = time.perf_counter()
    ts, env_state, m = fn(ts, env_state)
    jax.block_until_ready(m)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(cfg.iterations):
        ts, env_state, m = fn(ts, env_state)
    jax.block_until_ready(m)
    dt = (time.perf_counter() - t0) / cfg.iterations
    steps = n * fcfg.ppo.horizon
    row = {"model": cfg.model, "worlds": n, "env_steps_per_s": steps / dt,
           "seconds_per_iteration": dt, "compile_s": first - dt,
           "device": jax.devices()[0].device_kind}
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
            run_.log(n, {f"bench/{k}": v for k, v in row.items() if k not in ("model", "device")})
            print(json.dumps(row), flush=True)
        run_.path("bench_ppo.json").write_text(json.dumps(rows, indent=2))
    return rows
