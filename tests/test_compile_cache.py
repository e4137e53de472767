"""The commands' persistent compilation cache (s2e_jax/compile_cache.py): each case in a
fresh process, whose jax has no cache yet."""

from __future__ import annotations

import json
import os
import subprocess
import sys

# argv: cache folder; prints what enable() said for a bad size, off, then the folder, and
# the hits after one jitted call
CASE = r"""
import json, os, sys
import jax, jax.numpy as jp
from s2e_jax import compile_cache
out = {}
os.environ["S2E_COMPILE_CACHE_GB"] = "lots"
try:
    compile_cache.enable()
except ValueError as e:
    out["bad_size"] = str(e)
os.environ["S2E_COMPILE_CACHE_GB"] = "1"
os.environ["S2E_COMPILE_CACHE"] = "off"
out["off"] = compile_cache.enable()
out["off_config"] = jax.config.jax_compilation_cache_dir
os.environ["S2E_COMPILE_CACHE"] = sys.argv[1]
out["on"] = compile_cache.enable()
out["max_size"] = jax.config.jax_compilation_cache_max_size
out["again"] = compile_cache.enable()          # chosen now: kept
jax.block_until_ready(jax.jit(lambda x: jp.sin(x) @ x.T)(jp.ones((8, 8))))
out["hits"] = compile_cache.hits()
print("OUT", json.dumps(out))
"""


def _run(folder) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "S2E_COMPILE_CACHE")}
    env.update(JAX_PLATFORMS="cpu", JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    out = subprocess.run([sys.executable, "-c", CASE, str(folder)], env=env, text=True,
                         capture_output=True, timeout=300, check=True).stdout
    return json.loads(out.split("OUT ", 1)[1].splitlines()[0])


def test_a_second_process_loads_the_program_from_the_cache(tmp_path):
    folder = tmp_path / "xla"
    first = _run(folder)
    assert "S2E_COMPILE_CACHE_GB='lots'" in first["bad_size"]
    assert first["off"] is None and first["off_config"] is None
    assert first["on"] == first["again"] == str(folder)
    assert first["max_size"] == 2**30
    assert first["hits"] == 0
    written = [p for p in folder.iterdir() if p.name.endswith("-cache")]
    assert any(p.name.startswith("jit__lambda") for p in written)
    assert _run(folder)["hits"] == len(written)     # every program read back, none compiled


def test_every_command_turns_the_cache_on_before_it_runs(monkeypatch, tmp_path):
    """The wiring: ``cli`` enables the cache, then runs the job (here: one that fails on its
    input at once)."""
    from s2e_jax import cli, compile_cache

    calls = []
    monkeypatch.setattr(compile_cache, "enable", lambda: calls.append(1))
    assert cli.main(["export", str(tmp_path / "no-such-run")]) == 2
    assert calls == [1]


def test_the_tests_keep_their_own_cache():
    """A cache the caller chose (conftest's temp folder) is the one ``enable`` keeps."""
    import jax

    from s2e_jax import compile_cache

    chosen = jax.config.jax_compilation_cache_dir
    assert chosen and compile_cache.enable() == chosen

