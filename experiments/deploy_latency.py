"""CPU latency of one decision (``Policy.act`` + ``controller``, batch 1) per export format.

    JAX_PLATFORMS=cpu python -m experiments.deploy_latency [models=tiny,small] [calls=200]
        [formats=msgpack,stablehlo,onnx] [caches=none,features] [out=results/deploy-latency.md]

Per model (random weights; ``tiny`` with 4 anchors as in the tests, ``small`` as named) the
policy is written as ``policy.msgpack`` and exported with ``s2e export`` to each format,
precision and cache (``none``: the program runs the CNN on all k+1 frames and the goal image;
``features``: on the current frame only, ``Policy`` keeps the past frames' features and the
goal image's map) (each export runs its parity check); then each artefact is loaded with
``s2e_jax.deploy.Policy.load`` and timed over ``calls`` decisions (a new random frame
each, after 10 warm-up calls): p50 / p99 wall time of ``act`` + ``controller``.
``msgpack`` is the flax policy jitted in this process (what ``Policy.load`` does with it).
The table goes to ``runs/deploy-latency-<stamp>/latency.md`` beside its config.json (and to
``out``, if given).
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import pathlib
import platform
import sys
import tempfile
import time

import numpy as np

from experiments import report
from s2e_jax import cli
from s2e_jax.artifact import export_run
from s2e_jax.checkpoint import export_policy
from s2e_jax.config import to_dict
from s2e_jax.deploy import Policy, controller
from s2e_jax.export import ExportConfig
from s2e_jax.models.config import named
from s2e_jax.models.policy import S2EPolicy


@dataclasses.dataclass(frozen=True)
class DeployLatencyConfig:
    name: str = "deploy-latency"
    out_dir: str = "runs"
    models: tuple[str, ...] = ("tiny", "small")
    formats: tuple[str, ...] = ("msgpack", "stablehlo", "onnx")
    caches: tuple[str, ...] = ("none", "features")   # stablehlo / onnx: export cache=
    calls: int = 200                    # timed decisions per artefact
    out: str = ""                       # also write the table to this file


def presets() -> dict[str, DeployLatencyConfig]:
    return {"default": DeployLatencyConfig()}


COMMAND = cli.Command("experiments.deploy_latency", __doc__.split("\n")[0],
                      "experiments.deploy_latency:presets", "experiments.deploy_latency:run")


def make_policy_file(name: str, path: pathlib.Path) -> None:
    import jax
    import jax.numpy as jp

    model = named(name)
    if name == "tiny":
        model = dataclasses.replace(model, num_anchors=4)
    s, k = model.image_size, model.context
    obs = dict(frames=jp.zeros((1, k + 1, s, s, 3), jp.uint8), goal_point=jp.zeros((1, 2)),
               goal_image=jp.zeros((1, s, s, 3), jp.uint8))
    rng = np.random.default_rng(0)
    anchors = (rng.normal(size=(model.num_anchors, 2)) + [3.0, 0.0]).astype(np.float32)
    params = S2EPolicy(model).init(jax.random.PRNGKey(0), obs, anchors, jp.array([3]))["params"]
    export_policy(path, {"params": jax.device_get(params), "anchors": anchors},
                  {"model": to_dict(model), "step": 0})


def time_policy(path, calls: int) -> tuple[float, float]:
    pol = Policy.load(path)
    s = pol.image_size
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (16, s, s, 3), dtype=np.uint8)
    goal = rng.integers(0, 256, (s, s, 3), dtype=np.uint8)
    for i in range(10):
        controller(pol.act(frames[i % 16], [3.0, 0.5], goal))
    times = []
    for i in range(calls):
        t = time.perf_counter()
        controller(pol.act(frames[i % 16], [3.0, 0.5], goal))
        times.append(time.perf_counter() - t)
    ms = np.asarray(times) * 1e3
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99))


def run(cfg: DeployLatencyConfig) -> str:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in cfg.models:
            src = pathlib.Path(tmp) / name / "policy.msgpack"
            src.parent.mkdir()
            make_policy_file(name, src)
            runs = [("msgpack", "fp32", "none", src)] if "msgpack" in cfg.formats else []
            for fmt in ("stablehlo", "onnx"):
                if fmt not in cfg.formats:
                    continue
                for prec in ("fp32", "fp16"):
                    for cache in cfg.caches:
                        t = time.perf_counter()
                        out = export_run(ExportConfig(run=str(src), format=fmt,
                                                      precision=prec, cache=cache))
                        print(f"  export {name} {fmt} {prec} cache {cache}: "
                              f"{time.perf_counter() - t:.1f} s")
                        runs.append((fmt, prec, cache, out))
            for fmt, prec, cache, path in runs:
                p50, p99 = time_policy(path, cfg.calls)
                size = path.stat().st_size / 1e6
                rows.append((name, fmt, prec, cache, size, p50, p99))
                print(f"{name:6s} {fmt:10s} {prec} {cache:8s} {size:7.2f} MB  p50 {p50:7.2f} ms"
                      f"  p99 {p99:7.2f} ms")
    date = datetime.date.today().isoformat()
    lines = [f"{os.cpu_count()}-core CPU ({platform.processor() or platform.machine()}), "
             f"{date}, `python -m experiments.deploy_latency models={','.join(cfg.models)} "
             f"formats={','.join(cfg.formats)} caches={','.join(cfg.caches)} "
             f"calls={cfg.calls}`, "
             "batch 1, one decision = `Policy.act` + `controller`", "",
             "| model | format | precision | cache | file MB | p50 ms | p99 ms |",
             "|---|---|---|---|---:|---:|---:|"]
    lines += [f"| {n} | {f} | {p} | {c} | {s:.2f} | {a:.2f} | {b:.2f} |"
              for n, f, p, c, s, a, b in rows]
    text = "\n".join(lines)
    return report(cfg, "latency.md", text)


def main(argv=None) -> int:
    """``python -m experiments.deploy_latency [--preset P] [key=value ...]``"""
    return cli.run_experiment(COMMAND, argv)


if __name__ == "__main__":
    sys.exit(main())
