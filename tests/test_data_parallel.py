"""Data parallel pretraining step on 4 fake CPU devices matches the one-device step."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]

SCRIPT = r"""
import dataclasses, jax, jax.numpy as jp, numpy as np
assert jax.device_count() == 4, jax.devices()
from s2e_jax import pretrain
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
one = jax.devices()[0]
s1, m1 = step(jax.device_put(state, one), jax.device_put(pretrain.device_batch(batch), one),
              jax.device_put(anchors, one))
batch_sh, repl = pretrain.shardings(pretrain.data_mesh())
db = pretrain.device_batch(batch, batch_sh)
assert len(db["frames"].sharding.device_set) == 4
s4, m4 = step(jax.device_put(state, repl), db, jax.device_put(anchors, repl))
np.testing.assert_allclose(float(m1["loss/total"]), float(m4["loss/total"]), rtol=1e-5)
for a, b in zip(jax.tree.leaves(s1.params), jax.tree.leaves(s4.params), strict=True):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
print("OK", float(m1["loss/total"]), float(m4["loss/total"]))
"""


def test_four_devices_match_one():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "OK" in r.stdout
