"""Shared test set-up: CPU only, a persistent compilation cache in a temp folder, quiet progress."""

import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("S2E_QUIET", "1")

import jax  # noqa: E402
import pytest  # noqa: E402

# one cache per xdist worker: JAX writes entries in place, and a worker that reads an entry
# the other is still writing can crash in deserialisation (seen once, a segfault)
_CACHE = os.path.join(tempfile.gettempdir(), "s2e-jax-test-compile-cache-"
                      + os.environ.get("PYTEST_XDIST_WORKER", "main"))
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.fixture
def tmp_run_root(tmp_path):
    """A fresh folder for run directories."""
    return tmp_path / "runs"


@pytest.fixture(scope="session")
def exported(tmp_path_factory):
    """A 'pretrained' tiny BC policy (4 anchors, random weights) in the export format ->
    (path, params)."""
    import dataclasses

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
    params = S2EPolicy(model).init(jax.random.PRNGKey(3), obs, anchors, jp.array([3]))["params"]
    path = tmp_path_factory.mktemp("pol") / "policy.msgpack"
    export_policy(path, {"params": jax.device_get(params), "anchors": anchors},
                  {"model": to_dict(model), "step": 0})
    return str(path), params
