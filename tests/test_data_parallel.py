"""Data parallel pretraining step on 4 fake CPU devices matches the one-device step."""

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

# a tiny model, a fixed random batch (the same in every process), its state and jitted step
SETUP = r"""
import dataclasses, sys, jax, jax.numpy as jp, numpy as np
from s2e_jax import parallel, pretrain
cfg = pretrain.presets()["tiny"]
m = cfg.model
rng = np.random.default_rng(0)
B = 8
batch = dict(
    frames=rng.integers(0, 255, (B, m.context + 1, m.image_size, m.image_size, 3), dtype=np.uint8),
    goal_point=rng.normal(size=(B, 2)).astype(np.float32),
    goal_image=rng.integers(0, 255, (B, m.image_size, m.image_size, 3), dtype=np.uint8),
    waypoints=np.cumsum(rng.normal(1.0, 0.3, (B, m.horizon, 2)), 1).astype(np.float32),
    velocity_scale=rng.uniform(0.5, 1.5, B).astype(np.float32))
anchors = jp.asarray(rng.normal(size=(m.num_anchors, 2)) * 2, jp.float32)
state = pretrain.init_state(cfg, anchors)
step = jax.jit(lambda s, b, a: pretrain.train_step(cfg, s, b, a))
"""

SCRIPT = r"""
assert jax.device_count() == 4, jax.devices()
one = jax.devices()[0]
s1, m1 = step(jax.device_put(state, one), jax.device_put(parallel.device_batch(batch), one),
              jax.device_put(anchors, one))
batch_sh, repl = parallel.shardings(parallel.data_mesh())
db = parallel.device_batch(batch, batch_sh)
assert len(db["frames"].sharding.device_set) == 4
s4, m4 = step(jax.device_put(state, repl), db, jax.device_put(anchors, repl))
np.testing.assert_allclose(float(m1["loss/total"]), float(m4["loss/total"]), rtol=1e-5)
for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s4.params), strict=True):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
# gradient accumulation on the sharded batch (2 microbatches of every other sample, one per
# device each): the same loss, gradient norm and Adam moments as the one-device plain step
acc = jax.jit(lambda s, b, a: pretrain.train_step(dataclasses.replace(cfg, accum_steps=2),
                                                  s, b, a))
s4a, m4a = acc(jax.device_put(state, repl), db, jax.device_put(anchors, repl))
for k in ("loss/total", "train/grad_norm"):
    np.testing.assert_allclose(float(m1[k]), float(m4a[k]), rtol=1e-5, err_msg=k)
mu1, mu4 = (jax.tree.leaves(s.opt_state.inner_state[1][0].mu) for s in (s1, s4a))
scale = max(float(np.abs(np.asarray(x)).max()) for x in mu1)
for a, b in zip(mu1, mu4, strict=True):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-3, atol=1e-5 * scale)
print("OK", float(m1["loss/total"]), float(m4["loss/total"]))
"""


def test_four_devices_match_one():
    env = dict(os.environ, XLA_FLAGS=_flags(4),
               JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", SETUP + SCRIPT], env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "OK" in r.stdout


# before any computation: join the two-process group
JOIN = r"""
import sys
from s2e_jax import parallel
pid = int(sys.argv[1])
parallel.initialize_distributed(sys.argv[2], 2, pid)
parallel.initialize_distributed(sys.argv[2], 2, pid)   # again, as the next sweep run: no-op
"""

WORKER = r"""
assert jax.process_count() == 2 and jax.device_count() == 4 and jax.local_device_count() == 2
# reference: the whole batch on one local device of this process
one = jax.local_devices()[0]
s1, m1 = step(jax.device_put(state, one), jax.device_put(parallel.device_batch(batch), one),
              jax.device_put(anchors, one))
# data parallel over both processes: each feeds its half of the batch
batch_sh, repl = parallel.shardings(parallel.data_mesh())
local = {k: v[pid * B // 2:(pid + 1) * B // 2] for k, v in batch.items()}
db = parallel.device_batch(local, batch_sh)
assert db["frames"].shape[0] == B and len(db["frames"].sharding.device_set) == 4
from s2e_jax.parallel import synced   # compiled, then a barrier: gloo gives a new communicator 30 s
s2, m2 = synced(step, "dp step")(jax.device_put(state, repl), db, jax.device_put(anchors, repl))
loss2 = float(np.asarray(m2["loss/total"].addressable_data(0)))
np.testing.assert_allclose(float(m1["loss/total"]), loss2, rtol=1e-5)
for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s2.params), strict=True):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b.addressable_data(0)), rtol=1e-4,
                               atol=1e-6)
print("OK", pid, float(m1["loss/total"]), loss2)
jax.distributed.shutdown()
"""


def test_two_processes_over_loopback_match_one_device():
    """The multi-host path: jax.distributed over localhost, 2 processes x 2 CPU devices."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, XLA_FLAGS=_flags(2),
               JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    code = JOIN + SETUP + WORKER
    procs = [subprocess.Popen([sys.executable, "-c", code, str(i), f"127.0.0.1:{port}"],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
        assert "OK" in out


PPO_SCRIPT = r"""
import dataclasses, jax, numpy as np
assert jax.device_count() == 4, jax.devices()
from s2e_jax import finetune
cfg = dataclasses.replace(finetune.presets()["tiny"], envs=8)
s = finetune.Setup(cfg)
ts, env_state = finetune.init_state(cfg, s)
fn = lambda t, e: finetune.iteration(cfg, s, t, e)
one = jax.devices()[0]
t1, e1, m1 = jax.jit(fn)(*jax.device_put((ts, env_state), one))
ts4, es4 = finetune.place(cfg, ts, env_state)
assert len(es4.obs["frames"].sharding.device_set) == 4
t4, e4, m4 = jax.jit(fn)(ts4, es4)
for k in m1:
    np.testing.assert_allclose(np.asarray(m1[k]), np.asarray(m4[k]), rtol=2e-4, atol=1e-5,
                               err_msg=k)
# Adam moves every parameter by up to lr per update, also those whose exact gradient is zero
# (attention key biases, biases before a norm) where it amplifies float noise; so: parameters
# within that bound, and the update direction the same wherever the update is substantial.
updates = cfg.ppo.epochs * (cfg.envs * cfg.ppo.horizon // cfg.ppo.minibatch)
bound = 2 * cfg.ppo.lr * updates
leaves = zip(jax.tree.leaves(ts.params), jax.tree.leaves(t1.params), jax.tree.leaves(t4.params),
             strict=True)
moved = 0
for p0, a, b in leaves:
    p0, a, b = (np.asarray(x, np.float64).ravel() for x in (p0, a, b))
    np.testing.assert_allclose(a, b, rtol=0, atol=bound)
    d1, d4 = a - p0, b - p0
    if np.linalg.norm(d1) > 0.25 * cfg.ppo.lr * updates * np.sqrt(d1.size):
        moved += 1
        assert d1 @ d4 / (np.linalg.norm(d1) * np.linalg.norm(d4)) > 0.98
assert moved > 10, moved
# worlds that restarted play a layout reset inside the iteration (the layout refresh), whose
# first frame the sharded program renders with other float rounding: a colour may land one
# step away; all but a few pixels are identical
f1, f4 = (np.asarray(e.obs["frames"], np.int16) for e in (e1, e4))
assert np.abs(f1 - f4).max() <= 1 and (f1 != f4).mean() < 1e-3, (f1 != f4).mean()
print("OK", float(m1["ppo/loss"]), float(m4["ppo/loss"]))
"""


def test_ppo_iteration_on_four_devices_matches_one():
    """RAM-PPO: worlds sharded over 4 fake CPU devices, the same iteration as on one."""
    env = dict(os.environ, XLA_FLAGS=_flags(4),
               JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", PPO_SCRIPT], env=env, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "OK" in r.stdout

