"""The RAM-PPO update alone: ms per minibatch update for variants of the finetune config.

    python -m experiments.bench_update [model=small] [minibatch=4096] [updates=8]
        [variants='cross_attention=project;cross_attention=fold;attention=cudnn']

Issue 20.2: the update is about 60% of the RAM-PPO iteration (`s2e bench ppo`), and its
costliest kernels are the decoder's cross-attentions (BENCHMARKS.md, "Where the update's time
goes"). Timing it inside the whole iteration costs a 60 s compile of the env and the rollout
per variant; this times ``finetune.update`` alone (``updates`` minibatches of ``minibatch``
samples, one epoch: the same scan of PPO steps as in the iteration) on a synthetic rollout
buffer of the iteration's shapes: encoder memory drawn at random, actions drawn from the
policy itself, so the ratios start at one as after a rollout. Each variant is a
``;``-separated entry of ``key=value`` finetune overrides joined by ``,`` (e.g.
``attention=cudnn,cross_attention=project``); rows give ms per update, the projection to
one iteration of ``s2e bench ppo`` (``ppo.epochs x minibatches`` updates), the update's
matmul FLOPs (``s2e_jax/flops.py``) and MFU against ``peak_tflops``, compile seconds and,
against the first variant, the speed-up and the largest difference of the updated RAM
parameters after the first update (the variants are meant to compute the same maths). A
variant that fails (a kernel that does not take these shapes) gives a row with ``error``.

The table goes to ``runs/bench-update-<stamp>/update.md`` (and ``out``); each row is also
printed as a JSON line as soon as it is measured. ``profile_dir=DIR`` adds a ``jax.profiler``
trace of one timed call per variant (``DIR/<variant>/``, with the optimised HLO) for
``python -m experiments.profile_summary DIR/<variant>``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
import sys
import time

from experiments import report
from s2e_jax import cli
from s2e_jax.config import ConfigError, apply_overrides
from s2e_jax.finetune import FinetuneConfig


@dataclasses.dataclass(frozen=True)
class BenchUpdateConfig:
    name: str = "bench-update"
    out_dir: str = "runs"
    model: str = "small"
    minibatch: int = 4096            # samples per update (`s2e bench ppo` at 4k worlds: 4,096)
    updates: int = 8                 # minibatch updates timed per call (one scan)
    repeats: int = 3                 # timed calls after the compile and a warm-up call
    # ';'-separated variants, each ','-separated finetune overrides; the first is the baseline
    variants: str = "cross_attention=project;cross_attention=fold"
    seed: int = 0
    peak_tflops: float = 989.0       # the MFU's peak: H100 SXM bf16 dense
    out: str = ""
    # a jax.profiler trace of one timed call per variant under DIR/<variant> (with the
    # optimised HLO, update.hlo.txt) for experiments/profile_summary.py; "": none
    profile_dir: str = ""
    finetune: FinetuneConfig = FinetuneConfig(mode="ram", dtype="bfloat16")


def presets() -> dict[str, BenchUpdateConfig]:
    base = BenchUpdateConfig()
    return {"default": base,
            "tiny": dataclasses.replace(base, model="tiny", minibatch=32, updates=2, repeats=1)}


COMMAND = cli.Command("experiments.bench_update", __doc__.split("\n")[0],
                      "experiments.bench_update:presets", "experiments.bench_update:run")


def variant_configs(cfg: BenchUpdateConfig) -> list[tuple[str, FinetuneConfig]]:
    """``(label, finetune config)`` per variant, every override checked before any compile."""
    from s2e_jax.models.config import named

    labels = [v.strip() for v in cfg.variants.split(";") if v.strip()]
    if not labels:
        raise ConfigError("variants: give at least one (e.g. 'cross_attention=fold')")
    if cfg.minibatch < 1 or cfg.updates < 1 or cfg.repeats < 1:
        raise ConfigError(f"minibatch={cfg.minibatch}, updates={cfg.updates}, "
                          f"repeats={cfg.repeats}: each must be >= 1")
    horizon = cfg.finetune.ppo.horizon
    n = cfg.minibatch * cfg.updates
    if n % horizon:
        raise ConfigError(f"minibatch x updates = {n} must be a multiple of ppo.horizon "
                          f"({horizon})")
    base = dataclasses.replace(cfg.finetune, scratch=True, model=named(cfg.model),
                               envs=n // horizon,
                               ppo=dataclasses.replace(cfg.finetune.ppo, epochs=1,
                                                       minibatches=cfg.updates))
    out = []
    for label in labels:
        try:
            out.append((label, apply_overrides(base, [x.strip() for x in label.split(",")])))
        except ConfigError as e:
            raise ConfigError(f"variants: {label!r}: {e}") from None
    return out


def synthetic_buffer(fcfg: FinetuneConfig, s, ts, seed: int):
    """A flattened rollout buffer ``(Transition, advantages, returns)`` of ``fcfg.envs x
    horizon`` samples: random encoder memory of the rollout's shape, each sample's action
    drawn from the policy on it (its ``logp``, ``log_q`` and value as the rollout stores them)."""
    import jax
    import jax.numpy as jp

    from s2e_jax import distributions as dist
    from s2e_jax import finetune, ppo
    from s2e_jax.models.rl import RLPolicy

    env_state = jax.eval_shape(lambda k: s.env.reset(jax.random.split(k, fcfg.envs)),
                               jax.random.PRNGKey(0))
    _, (traj, _, _), _, _ = jax.eval_shape(lambda t, e: finetune.rollout(fcfg, s, t, e),
                                           ts, env_state)
    k_mem, k_act, k_adv, k_r = jax.random.split(jax.random.PRNGKey(seed), 4)
    memory = jax.random.normal(k_mem, traj.memory.shape, jp.float32).astype(traj.memory.dtype)
    mask = None if traj.mask is None else jp.ones(traj.mask.shape, bool)

    @jax.jit
    def act(params, memory, mask, key):
        gmm, _, value = s.rl.apply({"params": params}, memory, mask, s.anchors,
                                   method=RLPolicy.heads)
        shape, mode = dist.sample(gmm, key)
        return (mode, shape, ppo.joint_log_prob(gmm, mode, shape),
                ppo.mode_log_weight(gmm, mode), value)

    mode, shape, logp, log_q, value = act(ts.params, memory, mask, k_act)
    n = memory.shape[0]
    tr = ppo.Transition(memory=memory, mask=mask, mode=mode, shape=shape, logp=logp,
                        value=value, reward=jp.zeros((n,)), done=jp.zeros((n,)),
                        truncation=jp.zeros((n,)), log_q=log_q)
    return tr, jax.random.normal(k_adv, (n,)), jax.random.normal(k_r, (n,))


def profile_folder(label: str) -> str:
    """A variant's trace folder name: ``attention=cudnn,x=y`` -> ``attention-cudnn_x-y``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", label.replace(",", "_")).strip("-") or "variant"


def measure(cfg: BenchUpdateConfig, label: str, fcfg: FinetuneConfig) -> tuple[dict, object]:
    """One row and the RAM parameters after the first update (for the comparison)."""
    import jax

    from s2e_jax import finetune, flops, ppo

    row: dict = {"variant": label, "model": cfg.model, "minibatch": cfg.minibatch,
                 "updates": cfg.updates, "device": jax.devices()[0].device_kind}
    s = finetune.Setup(fcfg)
    ts = finetune.init_train_state(fcfg, s, jax.random.PRNGKey(cfg.seed))
    flat = synthetic_buffer(fcfg, s, ts, cfg.seed)
    row["memory_tokens"] = int(flat[0].memory.shape[1])
    k_perm = jax.random.PRNGKey(cfg.seed + 1)
    fn = jax.jit(lambda t, f, k: finetune.update(fcfg, s, t, f, k)[:3])
    # matmul FLOPs of one update as traced (forward and backward, s2e_jax/flops.py)
    row["flops_per_update"] = flops.count(fn, ts, flat, k_perm) / cfg.updates
    t0 = time.perf_counter()
    compiled = fn.lower(ts, flat, k_perm).compile()
    row["compile_s"] = time.perf_counter() - t0
    params, _, _ = jax.block_until_ready(compiled(ts, flat, k_perm))
    first, _, _ = ppo.split(params, s.mask)
    t0 = time.perf_counter()
    for _ in range(cfg.repeats):
        out = compiled(ts, flat, k_perm)
    jax.block_until_ready(out)
    ms = 1e3 * (time.perf_counter() - t0) / (cfg.repeats * cfg.updates)
    row["ms_per_update"] = ms
    row["mfu"] = row["flops_per_update"] / (ms * 1e-3) / (cfg.peak_tflops * 1e12)
    if cfg.profile_dir:
        from s2e_jax.bench_ppo import trace_once

        trace_once(pathlib.Path(cfg.profile_dir) / profile_folder(label), "update.hlo.txt",
                   compiled, ts, flat, k_perm)
    row["memory_dtype"] = str(flat[0].memory.dtype)
    # one `s2e bench ppo` iteration at 4k worlds: epochs x (4,096 x horizon / minibatch)
    # updates of this size (4,096: 5 x 32)
    pc = cfg.finetune.ppo
    row["update_s_per_iteration_4k"] = ms * 1e-3 * pc.epochs * 4096 * pc.horizon / cfg.minibatch
    return row, first


def run(cfg: BenchUpdateConfig) -> str:
    import jax
    import numpy as np

    rows, base = [], None
    for label, fcfg in variant_configs(cfg):
        try:
            row, first = measure(cfg, label, fcfg)
        except Exception as e:   # a kernel that does not take these shapes: say so, go on
            if isinstance(e, ConfigError):
                raise
            row, first = {"variant": label, "error": f"{type(e).__name__}: {str(e)[:200]}"}, None
        if first is not None:
            if base is None:
                base = (row, first)
            else:
                row["speedup"] = base[0]["ms_per_update"] / row["ms_per_update"]
                row["max_param_diff"] = max(
                    float(np.max(np.abs(np.asarray(a, np.float32) - np.asarray(b, np.float32))))
                    for a, b in zip(jax.tree.leaves(first), jax.tree.leaves(base[1]),
                                    strict=True))
        rows.append(row)
        print(json.dumps(row), flush=True)
    cols = ("variant", "ms_per_update", "speedup", "update_s_per_iteration_4k",
            "flops_per_update", "mfu", "compile_s", "max_param_diff", "error")
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    head = (f"RAM-PPO update alone: `{cfg.model}`, minibatch {cfg.minibatch}, "
            f"{cfg.updates} updates per call, {jax.devices()[0].device_kind}\n\n")
    return report(cfg, "update.md", head + "\n".join(lines),
                  extras={"update.json": json.dumps(rows, indent=2)})


def main(argv=None) -> int:
    """``python -m experiments.bench_update [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
