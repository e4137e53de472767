"""``s2e bench pretrain``: samples/s and model FLOPs utilisation of the AGDM train step.

The jitted step (forward, backward, AdamW) runs on a synthetic device batch (no loader), so
this measures the model; ``s2e bench data`` measures the input side. Model FLOPs per step are
counted from the jaxpr (``s2e_jax/flops.py``: matmuls and convolutions of the forward pass,
x 3 for forward + backward); MFU = model FLOPs / step time / the card's peak. XLA's cost
analysis of the compiled step is reported beside it (on GPU it misses most convolution work).
"""

from __future__ import annotations

import dataclasses
import json
import time

import jax
import jax.numpy as jp
import numpy as np


@dataclasses.dataclass(frozen=True)
class BenchPretrainConfig:
    name: str = "bench-pretrain"
    out_dir: str = "runs"
    models: tuple[str, ...] = ("small", "paper")
    batch_sizes: tuple[int, ...] = (256, 64)      # per model
    dtypes: tuple[str, ...] = ("bfloat16", "bfloat16")
    steps: int = 10
    peak_tflops: float = 989.0                    # H100 SXM bf16 dense


def presets() -> dict[str, BenchPretrainConfig]:
    base = BenchPretrainConfig()
    return {"default": base,
            "cpu": dataclasses.replace(base, models=("tiny",), batch_sizes=(8,),
                                       dtypes=("float32",), steps=3)}


def measure(model_name: str, batch: int, dtype: str, steps: int, peak: float) -> dict:
    from s2e_jax import pretrain
    from s2e_jax.models.config import named

    model = dataclasses.replace(named(model_name), dtype=dtype)
    cfg = dataclasses.replace(pretrain.presets()["small"], model=model)
    rng = np.random.default_rng(0)
    s, k, t = model.image_size, model.context, model.horizon
    b = dict(frames=jp.asarray(rng.integers(0, 255, (batch, k + 1, s, s, 3)), jp.uint8),
             goal_point=jp.asarray(rng.normal(size=(batch, 2)), jp.float32),
             goal_image=jp.asarray(rng.integers(0, 255, (batch, s, s, 3)), jp.uint8),
             waypoints=jp.asarray(np.cumsum(rng.normal(1, 0.3, (batch, t, 2)), 1), jp.float32),
             velocity_scale=jp.asarray(rng.uniform(0.5, 1.5, batch), jp.float32))
    anchors = jp.asarray(rng.normal(size=(model.num_anchors, 2)) * 3, jp.float32)
    state = pretrain.init_state(cfg, anchors)
    fn = jax.jit(lambda st, bb, a: pretrain.train_step(cfg, st, bb, a), donate_argnums=0)
    t0 = time.perf_counter()
    compiled = fn.lower(state, b, anchors).compile()
    compile_s = time.perf_counter() - t0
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
    n_params = sum(x.size for x in jax.tree.leaves(state.params))
    model_flops = 3 * forward_flops(model, batch)
    return {"model": model_name, "dtype": dtype, "batch": batch, "params_m": n_params / 1e6,
            "step_s": dt, "samples_per_s": batch / dt, "model_flops_per_step": model_flops,
            "mfu": model_flops / dt / (peak * 1e12), "xla_flops_per_step": flops,
            "xla_mfu": flops / dt / (peak * 1e12), "compile_s": compile_s,
            "device": jax.devices()[0].device_kind}


def forward_flops(model, batch: int) -> float:
    """Matmul + conv FLOPs of the policy's training forward pass on ``batch`` samples."""
    from s2e_jax import flops
    from s2e_jax.models.policy import S2EPolicy
    from s2e_jax.pretrain import dummy_obs

    net = S2EPolicy(model)
    obs = dummy_obs(model, batch)
    anchors = jp.zeros((model.num_anchors, 2))
    goal = jp.full((batch,), 3)
    params = jax.eval_shape(lambda: net.init(jax.random.PRNGKey(0), obs, anchors, goal))
    return flops.count(lambda p, o: net.apply(p, o, anchors, goal), params, obs)


def run(cfg: BenchPretrainConfig) -> list[dict]:
    from s2e_jax.run import Run

    if not len(cfg.models) == len(cfg.batch_sizes) == len(cfg.dtypes):
        from s2e_jax.config import ConfigError

        raise ConfigError("models, batch_sizes and dtypes must have the same length")
    rows = []
    with Run(cfg.out_dir, cfg.name, cfg) as run_:
        for i, (m, b, d) in enumerate(zip(cfg.models, cfg.batch_sizes, cfg.dtypes, strict=True)):
            row = measure(m, b, d, cfg.steps, cfg.peak_tflops)
            rows.append(row)
            run_.log(i, {f"bench/{k}": v for k, v in row.items()})
            print(json.dumps(row), flush=True)
        run_.path("bench_pretrain.json").write_text(json.dumps(rows, indent=2))
    return rows
