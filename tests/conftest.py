"""Shared test set-up: CPU only, a persistent compilation cache in a temp folder, quiet progress."""

import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("S2E_QUIET", "1")

import jax  # noqa: E402
import pytest  # noqa: E402

_CACHE = os.path.join(tempfile.gettempdir(), "s2e-jax-test-compile-cache")
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.fixture
def tmp_run_root(tmp_path):
    """A fresh folder for run directories."""
    return tmp_path / "runs"
