"""Multi-process runs over loopback (jax.distributed, CPU devices) and the benchmarks'
device-count rows; apart from test_data_parallel.py so pytest-xdist runs the two files side
by side."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow   # job-level: `make test-fast` skips this file


def _flags(devices: int) -> str:
    """The suite's XLA_FLAGS (tests/conftest.py: the fast-compile ones) with ``devices``
    fake CPU devices."""
    return f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}"


def _coordinator() -> str:
    """``127.0.0.1:<a free port>`` for ``jax.distributed``."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"127.0.0.1:{s.getsockname()[1]}"


def _run_together(script: str, jobs, timeout: float = 900) -> list[str]:
    """``python -c script *argv`` for every ``(cpu_devices, argv)`` of ``jobs``, all at once;
    waits for all of them, checks that each exited 0 -> their stdouts."""
    procs = []
    for devices, argv in jobs:
        env = dict(os.environ, XLA_FLAGS=_flags(devices),
                   JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT), S2E_QUIET="1")
        procs.append(subprocess.Popen([sys.executable, "-c", script, *map(str, argv)], env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True))
    outs = [p.communicate(timeout=timeout) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
    return [out for out, _ in outs]


# `s2e finetune` as one run of 2 processes x 2 CPU devices (argv: process id or "ref",
# coordinator, out dir) and, as the reference, one process with 4 devices
PPO_RUN = r"""
import dataclasses, json, sys, jax
from s2e_jax import finetune
from s2e_jax.parallel import DistributedConfig
who, coordinator, out = sys.argv[1:4]
cfg = dataclasses.replace(finetune.presets()["tiny"], envs=8, iterations=2, out_dir=out,
                          name="mh" if who != "ref" else "ref")
if who != "ref":
    cfg = dataclasses.replace(cfg, distributed=DistributedConfig(True, coordinator, 2, int(who)))
last = finetune.run(cfg).metrics
assert jax.device_count() == 4 and jax.process_count() == (1 if who == "ref" else 2)
print("LAST", json.dumps({k: v for k, v in last.items() if k != "wall_s"}))
"""


def test_finetune_run_over_two_processes_matches_four_devices(tmp_path):
    """The multi-host RAM-PPO path end to end: `finetune.run` with distributed=true over
    loopback (2 processes x 2 CPU devices) writes one run folder (process 0's) with one
    metrics log and a checkpoint per iteration, and logs what one 4-device process logs."""
    import json

    import numpy as np

    from s2e_jax.checkpoint import Checkpointer
    from s2e_jax.run import read_metrics

    coordinator = _coordinator()
    outs = _run_together(PPO_RUN, [(devices, (who, coordinator, tmp_path))
                                   for who, devices in (("0", 2), ("1", 2), ("ref", 4))])
    last = [json.loads(out.split("LAST ", 1)[1].splitlines()[0]) for out in outs]
    mh = sorted(tmp_path.glob("mh-*"))
    assert len(mh) == 1, mh
    rows = read_metrics(mh[0])
    assert [r["step"] for r in rows] == [1, 2]
    with Checkpointer(mh[0] / "checkpoints") as ckpt:
        assert ckpt.latest_step() == 2
    assert last[0] == last[1]                  # both processes saw the same metrics
    for k, v in last[2].items():
        np.testing.assert_allclose(last[0][k], v, rtol=2e-4, atol=1e-5, err_msg=k)


# `s2e pretrain` in 2 processes x 2 CPU devices (argv: process id, coordinator, shards, out):
# a 6-step run (as the one run of an anchor sweep), and the same run stopped at step 3 and
# resumed
PRETRAIN_RUN = r"""
import dataclasses, pathlib, sys
from s2e_jax import pretrain, sweep
from s2e_jax.data.loader import LoaderConfig
from s2e_jax.parallel import DistributedConfig
pid, coordinator, shards, out = sys.argv[1:5]
cfg = dataclasses.replace(pretrain.presets()["tiny"], steps=6, checkpoint_every=3,
                          eval_every=6, log_every=1,
                          data=LoaderConfig(sources=(shards,), batch_size=4, threads=2),
                          distributed=DistributedConfig(True, coordinator, 2, int(pid)))
# the sweep joins the processes before its folder is agreed on; the later runs' joins no-ops
sweep.run(sweep.SweepConfig(out_dir=f"{out}/a", counts=(cfg.model.num_anchors,), base=cfg))
cfg_b = dataclasses.replace(cfg, out_dir=f"{out}/b", steps=3)
pretrain.run(cfg_b)
(run_b,) = pathlib.Path(out, "b").iterdir()
pretrain.run(dataclasses.replace(cfg_b, steps=6, resume=str(run_b)))
print("OK", pid)
"""


def test_pretrain_resume_over_two_processes_is_exact(tmp_path):
    """The multi-host pretraining path end to end: over loopback (2 processes x 2 CPU
    devices, each reading its share of the stream), a run stopped at step 3 and resumed
    (every process gets its own loader state back) ends with the parameters of the run that
    did not stop; its checkpoints export from one process. The uninterrupted run is an anchor
    sweep's one run: one sweep folder, its table written once."""
    import jax
    import numpy as np

    from s2e_jax.data import bench as data_bench
    from s2e_jax.export import ExportConfig
    from s2e_jax.export import run as export_run
    from s2e_jax.restore import load_exported

    shards = data_bench.synthetic(str(tmp_path / "syn"), n=6, steps=24, size=16)
    coordinator = _coordinator()
    outs = _run_together(PRETRAIN_RUN, [(2, (i, coordinator, shards, tmp_path / "out"))
                                        for i in range(2)])
    for out in outs:
        assert "OK" in out
    (sweep_dir,) = (tmp_path / "out" / "a").iterdir()
    assert "| 4 |" in (sweep_dir / "anchors.md").read_text()
    runs = [sorted(sweep_dir.glob("anchors-*")), sorted((tmp_path / "out" / "b").iterdir())]
    assert [len(r) for r in runs] == [1, 1], runs       # one folder per run, process 0's
    trees = []
    for x, (run_dir,) in zip("ab", runs, strict=True):
        out = export_run(ExportConfig(run=str(run_dir), out=str(tmp_path / f"{x}.msgpack")))
        trees.append(load_exported(out)[0])
    for a, b in zip(*(jax.tree.leaves(t) for t in trees), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


BENCH_SCALING = r"""
import dataclasses, json, sys, jax
from s2e_jax import bench_ppo, bench_pretrain
out = sys.argv[1]
ppo_rows = bench_ppo.run(dataclasses.replace(bench_ppo.presets()["tiny"], out_dir=out,
                                             devices=(1, 2), split_timing=False))
pre_rows = bench_pretrain.run(dataclasses.replace(bench_pretrain.presets()["cpu"],
                                                  out_dir=out, devices=(1, 2), steps=1))
print("ROWS", json.dumps([ppo_rows, pre_rows]))
"""


def test_benchmarks_scale_over_devices(tmp_path):
    """`s2e bench ppo|pretrain devices=1,2` on 4 fake CPU devices: one row per device count,
    worlds / batch per device, the work really split, efficiency against one device."""
    import json

    (out,) = _run_together(BENCH_SCALING, [(4, (tmp_path,))])
    ppo_rows, pre_rows = json.loads(out.split("ROWS ", 1)[1].splitlines()[0])
    assert [(x["devices"], x["devices_used"], x["worlds"]) for x in ppo_rows] == [
        (1, 1, 4), (2, 2, 8)]
    assert [(x["devices"], x["devices_used"], x["batch"]) for x in pre_rows] == [
        (1, 1, 8), (2, 2, 16)]
    for rows, key in ((ppo_rows, "env_steps_per_s"), (pre_rows, "samples_per_s")):
        one, two = rows
        assert one["scaling_efficiency"] == 1.0
        assert two["scaling_efficiency"] == two[key] / (2 * one[key]) > 0


# 2 processes x 2 CPU devices (argv: process id, coordinator, delay): process 1 starts its
# collectives `delay` s after process 0, as a slow compile or env build on a loaded host does
DRIFT_RUN = r"""
import sys, time, jax, numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
from s2e_jax import parallel
from s2e_jax.parallel import initialize_distributed
pid, coordinator, delay = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
initialize_distributed(coordinator, 2, pid)
mesh = Mesh(np.array(jax.devices()), ("data",))
x = jax.make_array_from_callback((4,), NamedSharding(mesh, P("data")),
                                 lambda i: np.arange(1.0, 5.0)[i])
time.sleep(delay * pid)
names = parallel.gathered(f"p{pid}")              # one device per process: a first communicator
time.sleep(delay * pid)
total = parallel.synced(jax.jit(lambda a: a.sum(), out_shardings=NamedSharding(mesh, P())),
                        "sum")(x)                 # all four devices: a second one
print("OUT", names, float(total))
"""


def test_processes_far_apart_meet_before_collectives():
    """gloo (JAX's CPU collectives) waits 30 s for the other processes when a communicator
    opens. `gathered` and `synced` programs meet the other processes at a coordination-service
    barrier first, so one process 35 s behind the other (twice) still gets its results."""
    coordinator = _coordinator()
    for out in _run_together(DRIFT_RUN, [(2, (i, coordinator, 35)) for i in range(2)], 600):
        assert "OUT ['p0', 'p1'] 10.0" in out, out
