"""What XLA flags do to the suite's costliest kind of program, the tiny NavBench-MJX eval
chunk (an env rollout with the expert, then with a tiny BC policy): CPU seconds of trace,
lower, compile and two runs, one fresh process per flag set, no persistent cache.

    python tests/compile_flags.py                       # the suite's flags, then each extra
    python tests/compile_flags.py --xla_cpu_use_thunk_runtime=false ...

Process CPU time (all threads), not wall clock, so that a busy machine moves the figures
less; BENCHMARKS.md "Test suite" has the results."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

SUITE = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"  # conftest
EXTRA = ("", "--xla_llvm_disable_expensive_passes=true",
         "--xla_cpu_parallel_codegen_split_count=1", "--xla_cpu_use_thunk_runtime=false",
         "--xla_cpu_copy_insertion_use_region_analysis=false",
         "--xla_cpu_enable_concurrency_optimized_scheduler=false")


def probe(policy: str) -> dict:
    """In this process (XLA_FLAGS already set): the chunk's stages, per driver."""
    import dataclasses

    import jax
    import jax.numpy as jp
    import numpy as np

    from s2e_jax import evaluate

    cfg = evaluate.presets()["tiny"]
    eps = evaluate.suite(cfg.bench, cfg.tasks)
    ix = np.arange(cfg.batch) % len(eps["scene"])
    out = {}
    for kind in ("expert", "bc"):
        if kind == "expert":
            d = evaluate.Driver(kind="expert", env_cfg=evaluate.bench_env("wheeled",
                                                                          cfg.image_size))
        else:
            d, _ = evaluate.load_driver(policy, "wheeled", cfg.goal, cfg.spacing)
        fn = evaluate._suite_fn(dataclasses.replace(d, weights=None), cfg.bench.steps, False)
        args = (d.weights, jp.asarray(False), eps["scene_key"][ix], eps["route_key"][ix],
                eps["task"][ix], eps["rng"][ix])
        t = [time.process_time()]
        traced = fn.trace(*args)
        t.append(time.process_time())
        lowered = traced.lower()
        t.append(time.process_time())
        compiled = lowered.compile()
        t.append(time.process_time())
        for _ in range(2):
            jax.block_until_ready(compiled(*args))
            t.append(time.process_time())
        steps = [round(b - a, 2) for a, b in zip(t[:-1], t[1:], strict=True)]
        out[kind] = dict(zip(("trace", "lower", "compile", "run1", "run2"), steps,
                             strict=True))
    return out


def _tiny_policy(path: str) -> None:
    import dataclasses

    import jax
    import jax.numpy as jp
    import numpy as np

    from s2e_jax.checkpoint import export_policy
    from s2e_jax.config import to_dict
    from s2e_jax.models.config import named
    from s2e_jax.models.policy import S2EPolicy

    model = dataclasses.replace(named("tiny"), num_anchors=4)
    s = model.image_size
    obs = dict(frames=jp.zeros((1, model.context + 1, s, s, 3), jp.uint8),
               goal_point=jp.zeros((1, 2)), goal_image=jp.zeros((1, s, s, 3), jp.uint8))
    anchors = np.array([[4.0, 0.0], [3.0, 2.0], [3.0, -2.0], [1.0, 0.0]], np.float32)
    params = S2EPolicy(model).init(jax.random.PRNGKey(3), obs, anchors, jp.array([3]))
    export_policy(path, {"params": jax.device_get(params["params"]), "anchors": anchors},
                  {"model": to_dict(model), "step": 0})


def main(argv: list[str]) -> int:
    if argv[:1] == ["--probe"]:
        print(json.dumps(probe(argv[1])))
        return 0
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory() as tmp:
        policy = os.path.join(tmp, "policy.msgpack")
        _tiny_policy(policy)
        for extra in (argv or EXTRA):
            env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=f"{SUITE} {extra}".strip(),
                       PYTHONPATH=root, JAX_ENABLE_COMPILATION_CACHE="false")
            p = subprocess.run([sys.executable, __file__, "--probe", policy], env=env,
                               capture_output=True, text=True)
            line = p.stdout.strip().splitlines()[-1] if p.returncode == 0 else \
                json.dumps({"error": p.stderr.strip().splitlines()[-1:]})
            print(f"{extra or '(the suite flags)'}: {line}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
