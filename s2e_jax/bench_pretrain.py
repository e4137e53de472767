"""``s2e bench pretrain``: samples/s and model FLOPs utilisation of the AGDM train step.

The jitted step (forward, backward, AdamW) runs on a synthetic device batch (no loader), so
this measures the model; ``s2e bench data`` measures the input side. Model FLOPs per step are
counted from the jaxpr (``s2e_jax/flops.py``: matmuls and convolutions of the forward pass,
x 3 for forward + backward); MFU = model FLOPs / step time / the card's peak. XLA's cost
analysis of the compiled step is reported beside it (on GPU it misses most convolution work;
with several devices it counts one device's partitioned program; with ``accum_steps`` one
microbatch's loop body). ``accum_steps=K`` runs each batch as K accumulated microbatches
(pretrain's gradient accumulation: the paper's batch 256 at the memory of 256 / K).
``devices=1,2,4`` repeats every row data parallel on that many devices with the batch per
device, and reports the scaling efficiency against the one-device row.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys
import time

import jax
import jax.numpy as jp
import numpy as np

from s2e_jax import compile_cache, flops, parallel, pretrain
from s2e_jax.bench_ppo import device_counts, trace_once, with_scaling
from s2e_jax.models.config import check, named
from s2e_jax.models.policy import S2EPolicy
from s2e_jax.pretrain import dummy_obs
from s2e_jax.run import Run


@dataclasses.dataclass(frozen=True)
class BenchPretrainConfig:
    name: str = "bench-pretrain"
    out_dir: str = "runs"
    models: tuple[str, ...] = ("small", "paper")
    batch_sizes: tuple[int, ...] = (256, 64)      # per model, per device
    dtypes: tuple[str, ...] = ("bfloat16", "bfloat16")
    steps: int = 10
    attention: str = "flax"                       # model.attention of every row
    norm_dtype: str = "compute"                   # model.norm_dtype of every row
    conv_padding: str = "same"                    # model.conv_padding of every row
    attention_bias: str = "keys"                  # model.attention_bias of every row
    # every row's batch as this many accumulated microbatches (pretrain's accum_steps)
    accum_steps: int = 1
    peak_tflops: float = 989.0                    # H100 SXM bf16 dense
    # data-parallel scaling: every row at each device count, the batch per device (weak
    # scaling: n devices step n x batch); 0: every local device
    devices: tuple[int, ...] = (0,)
    # a jax.profiler trace of one timed step per row under this folder (with a Perfetto JSON
    # and the optimised HLO that experiments/profile_summary.py reads); "": none
    profile_dir: str = ""


def presets() -> dict[str, BenchPretrainConfig]:
    base = BenchPretrainConfig()
    return {"default": base,
            "cpu": dataclasses.replace(base, models=("tiny",), batch_sizes=(8,),
                                       dtypes=("float32",), steps=3)}


def random_batch(model, batch: int, seed: int = 0) -> tuple[dict, jax.Array]:
    """A random AGDM batch of ``batch`` samples for ``model`` (frames, goal, waypoints,
    velocity scale) and random anchors ``[M, 2]``."""
    rng = np.random.default_rng(seed)
    s, k, t = model.image_size, model.context, model.horizon
    b = dict(frames=jp.asarray(rng.integers(0, 255, (batch, k + 1, s, s, 3)), jp.uint8),
             goal_point=jp.asarray(rng.normal(size=(batch, 2)), jp.float32),
             goal_image=jp.asarray(rng.integers(0, 255, (batch, s, s, 3)), jp.uint8),
             waypoints=jp.asarray(np.cumsum(rng.normal(1, 0.3, (batch, t, 2)), 1), jp.float32),
             velocity_scale=jp.asarray(rng.uniform(0.5, 1.5, batch), jp.float32))
    return b, jp.asarray(rng.normal(size=(model.num_anchors, 2)) * 3, jp.float32)


def measure(model_name: str, per_device: int, dtype: str, steps: int, peak: float,
            devices: int = 1, attention: str = "flax", profile_dir: str = "",
            norm_dtype: str = "compute", accum_steps: int = 1,
            conv_padding: str = "same", attention_bias: str = "keys") -> dict:
    """One row: the jitted AGDM step on ``per_device`` x ``devices`` samples (batch sharded
    over the first ``devices`` devices, state replicated)."""
    batch = per_device * devices
    model = dataclasses.replace(named(model_name), dtype=dtype, attention=attention,
                                norm_dtype=norm_dtype, conv_padding=conv_padding,
                                attention_bias=attention_bias)
    check(model)
    cfg = dataclasses.replace(pretrain.presets()["small"], model=model, accum_steps=accum_steps)
    if accum_steps < 1 or per_device % accum_steps:
        from s2e_jax.config import ConfigError

        raise ConfigError(f"accum_steps={accum_steps}: must be >= 1 and divide the batch per "
                          f"device ({per_device})")
    b, anchors = random_batch(model, batch)
    batch_sh, repl = parallel.shardings(parallel.data_mesh(devices))
    b = jax.device_put(b, batch_sh)
    state, anchors = jax.device_put((pretrain.init_state(cfg, anchors), anchors), repl)
    fn = jax.jit(lambda st, bb, a: pretrain.train_step(cfg, st, bb, a), donate_argnums=0)
    what = (f"{model_name} {dtype} batch {batch}"
            + (f" ({accum_steps} x {per_device // accum_steps})" if accum_steps > 1 else "")
            + f" on {devices} device(s)")
    _say(f"{what}: compiling the AGDM step")
    t0, h0 = time.perf_counter(), compile_cache.hits()
    compiled = fn.lower(state, b, anchors).compile()
    compile_s = time.perf_counter() - t0
    cache_hit = compile_cache.hits() > h0     # compile_s a load from the persistent cache
    _say(f"{what}: compiled in {compile_s:.1f} s; timing {steps} steps")
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    flops = float(cost.get("flops", float("nan"))) if cost else float("nan")
    state, m = compiled(state, b, anchors)
    jax.block_until_ready(m)
    t0 = time.perf_counter()
    for _ in range(steps):
        state, m = compiled(state, b, anchors)
    jax.block_until_ready(m)
    dt = (time.perf_counter() - t0) / steps
    if profile_dir:
        where = (pathlib.Path(profile_dir)
                 / f"{model_name}-{dtype}-norm_{norm_dtype}-pad_{conv_padding}-batch{batch}"
                   f"-devices{devices}{'-bias_outputs' if attention_bias == 'outputs' else ''}")
        _say(f"{what}: tracing one step into {where}")
        state, m = trace_once(where, "step.hlo.txt", compiled, state, b, anchors)
    n_params = sum(x.size for x in jax.tree.leaves(state.params))
    model_flops = 3 * forward_flops(model, batch)
    stats = jax.devices()[0].memory_stats() or {}
    return {"model": model_name, "dtype": dtype, "attention": attention,
            "norm_dtype": norm_dtype, "conv_padding": conv_padding,
            "attention_bias": attention_bias, "accum_steps": accum_steps, "devices": devices,
            "batch": batch,
            "per_device": per_device, "devices_used": len(b["frames"].sharding.device_set),
            "params_m": n_params / 1e6,
            "step_s": dt, "samples_per_s": batch / dt, "model_flops_per_step": model_flops,
            "mfu": model_flops / dt / (peak * 1e12 * devices), "xla_flops_per_step": flops,
            "xla_mfu": flops / dt / (peak * 1e12), "compile_s": compile_s,
            "compile_cache_hit": cache_hit,
            **({"peak_mem_gb": stats["peak_bytes_in_use"] / 1e9}
               if "peak_bytes_in_use" in stats else {}),
            "device": jax.devices()[0].device_kind}


def _say(msg: str) -> None:
    """What the benchmark is doing (stderr, so the stdout rows stay JSON lines)."""
    print(f"bench pretrain: {msg}", file=sys.stderr, flush=True)


def forward_flops(model, batch: int) -> float:
    """Matmul + conv FLOPs of the policy's training forward pass on ``batch`` samples."""
    net = S2EPolicy(model)
    obs = dummy_obs(model, batch)
    anchors = jp.zeros((model.num_anchors, 2))
    goal = jp.full((batch,), 3)
    params = jax.eval_shape(lambda: net.init(jax.random.PRNGKey(0), obs, anchors, goal))
    return flops.count(lambda p, o: net.apply(p, o, anchors, goal), params, obs)


def run(cfg: BenchPretrainConfig) -> list[dict]:
    if not len(cfg.models) == len(cfg.batch_sizes) == len(cfg.dtypes):
        from s2e_jax.config import ConfigError

        raise ConfigError("models, batch_sizes and dtypes must have the same length")

    rows = []
    grid = [(n, *spec) for n in device_counts(cfg.devices)
            for spec in zip(cfg.models, cfg.batch_sizes, cfg.dtypes, strict=True)]
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        for i, (n, m, b, d) in enumerate(grid):
            row = measure(m, b, d, cfg.steps, cfg.peak_tflops, n, cfg.attention,
                          cfg.profile_dir, cfg.norm_dtype, cfg.accum_steps, cfg.conv_padding,
                          cfg.attention_bias)
            rows.append(row)
            with_scaling([r for r in rows if r["model"] == m and r["dtype"] == d],
                         "samples_per_s")
            run_.log(i, {f"bench/{k}": v for k, v in row.items()})
            print(json.dumps(row), flush=True)
        run_.path("bench_pretrain.json").write_text(json.dumps(rows, indent=2))
    return rows
