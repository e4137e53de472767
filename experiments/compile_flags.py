"""CPU compile time of the test suite's typical programs under sets of ``XLA_FLAGS``.

    JAX_PLATFORMS=cpu python -m experiments.compile_flags [programs=env,pretrain]
        [flags='FLAGS;FLAGS']          # flag sets separated by ';' (default: the two below)

Each (program, flag set) runs in a fresh Python process with the persistent compilation cache
off, so every row is a cold compile: trace + lowering, XLA compile, the first and the second
call (seconds), and a checksum of the outputs (flags that change the numbers show it); the
last two columns are the process's CPU seconds (all threads) of trace + lowering and of the
compile, which a busy machine moves less than the wall clock. The
programs are the tests' tiny configs:

- ``env``: reset + a 4-step scan of ``SidewalkEnv.step`` vmapped over 4 worlds (3 + 3
  obstacle slots, 2 pedestrians, a 16x16 RGB-D camera), as ``tests/test_envs.py`` builds it;
- ``pretrain``: one AGDM train step of the ``tiny`` pretraining preset (batch 4).

``tests/conftest.py`` sets the suite's flags from what this measures (BENCHMARKS.md, "Test
suite"). The table goes to ``runs/compile-flags-<stamp>/compile.md`` (and ``out``, if given).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import subprocess
import sys

from experiments import report
from s2e_jax import cli
from s2e_jax.config import ConfigError

ROOT = pathlib.Path(__file__).resolve().parents[1]

# one program, timed, in a child process (argv: program name); prints one JSON line
_CHILD = r"""
import json, sys, time
import jax, jax.numpy as jp
jax.config.update("jax_enable_compilation_cache", False)
which = sys.argv[1]
if which == "env":
    from envs.config import CameraConfig, EnvConfig, SceneConfig
    from envs.sidewalk import SidewalkEnv
    scene = SceneConfig(max_box_obstacles=3, max_round_obstacles=3, max_pedestrians=2,
                        obstacles_min=1, obstacles_max=6, pedestrians_min=1, pedestrians_max=2)
    env = SidewalkEnv(EnvConfig(task="both", scene=scene,
                                camera=CameraConfig(height=16, width=16, history=2)))

    def fn(keys):
        s = jax.vmap(env.reset)(keys)
        a = jp.full((keys.shape[0], env.cfg.horizon, 2), 0.3)
        def body(s, _):
            s = jax.vmap(env.step)(s, a)
            return s, s.reward
        return jax.lax.scan(body, s, None, length=4)[1]
    args = (jax.random.split(jax.random.PRNGKey(0), 4),)
else:
    from s2e_jax import pretrain
    from s2e_jax.bench_pretrain import random_batch
    cfg = pretrain.presets()["tiny"]
    batch, anchors = random_batch(cfg.model, 4)
    state = pretrain.init_state(cfg, anchors, None)
    fn = lambda st, bb: pretrain.train_step(cfg, st, bb, anchors)[1]
    args = (state, batch)
c0 = time.process_time()
t0 = time.perf_counter(); lowered = jax.jit(fn).lower(*args)
c1 = time.process_time()
t1 = time.perf_counter(); compiled = lowered.compile()
c2 = time.process_time()
t2 = time.perf_counter(); out = jax.block_until_ready(compiled(*args))
t3 = time.perf_counter(); out = jax.block_until_ready(compiled(*args))
t4 = time.perf_counter()
total = float(sum(jp.sum(x.astype(jp.float32)) for x in jax.tree.leaves(out)))
print("ROW", json.dumps(dict(lower_s=t1 - t0, compile_s=t2 - t1, first_s=t3 - t2,
                             second_s=t4 - t3, checksum=total, lower_cpu_s=c1 - c0,
                             compile_cpu_s=c2 - c1)))
"""


@dataclasses.dataclass(frozen=True)
class CompileFlagsConfig:
    name: str = "compile-flags"
    out_dir: str = "runs"
    programs: tuple[str, ...] = ("env", "pretrain")
    # flag sets separated by ';' (one string: the config parser splits tuples on ',')
    flags: str = ("--xla_backend_optimization_level=0;"
                  "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false")
    out: str = ""                       # also write the table to this file


def presets() -> dict[str, CompileFlagsConfig]:
    return {"default": CompileFlagsConfig()}


COMMAND = cli.Command("experiments.compile_flags", __doc__.split("\n")[0],
                      "experiments.compile_flags:presets", "experiments.compile_flags:run")


def measure(program: str, flags: str) -> dict:
    """One cold compile of ``program`` under ``flags`` in a fresh process -> its timings."""
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu", S2E_QUIET="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-c", _CHILD, program], env=env, text=True,
                       capture_output=True, timeout=1800)
    if p.returncode != 0 or "ROW " not in p.stdout:
        raise RuntimeError(f"{program} under XLA_FLAGS={flags!r} failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.split("ROW ", 1)[1].splitlines()[0])


def run(cfg: CompileFlagsConfig) -> str:
    unknown = set(cfg.programs) - {"env", "pretrain"}
    if unknown:
        raise ConfigError(f"programs: unknown {sorted(unknown)} (env, pretrain)")
    sets = [f.strip() for f in cfg.flags.split(";") if f.strip()]
    lines = ["| program | XLA_FLAGS | trace + lower s | compile s | first call s | "
             "second call s | checksum | trace + lower CPU s | compile CPU s |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for program in cfg.programs:
        for flags in sets:
            r = measure(program, flags)
            lines.append(f"| {program} | `{flags}` | {r['lower_s']:.1f} | {r['compile_s']:.1f}"
                         f" | {r['first_s']:.2f} | {r['second_s']:.3f} | {r['checksum']:.6g} | "
                         f"{r['lower_cpu_s']:.1f} | {r['compile_cpu_s']:.1f} |")
            print(lines[-1], flush=True)
    text = "\n".join(lines)
    return report(cfg, "compile.md", text)


def main(argv=None) -> int:
    """``python -m experiments.compile_flags [--preset P] [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
