"""The persistent XLA compilation cache of the ``s2e`` commands.

Every job compiles its programs once per (program, device kind, jax version, XLA flags); a
rerun, a resume or another evaluation of the same config then loads them from disk instead
of compiling again (the RAM-PPO iteration: about a minute of compile on a GPU, once).

- ``S2E_COMPILE_CACHE``: unset -> ``$XDG_CACHE_HOME/s2e-jax/xla`` (``~/.cache/s2e-jax/xla``);
  a folder; ``0`` / ``off`` / ``none`` / empty: no cache.
- ``S2E_COMPILE_CACHE_GB`` (default 8; 0: no limit): past this size the least recently
  used entries are removed.
- A cache already chosen (``JAX_COMPILATION_CACHE_DIR``, or ``jax.config`` set by the
  caller, as the tests do) is left as it is.

``hits()`` counts this process's programs loaded from the cache, so that a benchmark row can
say whether its ``compile_s`` was a compile or a load.
"""

from __future__ import annotations

import os
import pathlib
import sys

_OFF = ("0", "off", "none", "false", "")
_hits = 0
_listening = False


def _count(event: str, **_) -> None:
    global _hits
    if event == "/jax/compilation_cache/cache_hits":
        _hits += 1


def listen() -> None:
    """Start counting cache hits (once per process)."""
    global _listening
    if not _listening:
        import jax

        jax.monitoring.register_event_listener(_count)
        _listening = True


def hits() -> int:
    """Programs this process has loaded from the persistent cache so far (counted from the
    first call of ``hits`` or ``enable``)."""
    listen()
    return _hits


def default_dir() -> pathlib.Path:
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(root) / "s2e-jax" / "xla"


def enable() -> str | None:
    """Turn the cache on for this process (before its first compile); returns its folder, or
    None when it is off. Raises ``ValueError`` naming the variable for a bad size."""
    import jax

    listen()
    chosen = jax.config.jax_compilation_cache_dir
    if chosen:
        return chosen
    value = os.environ.get("S2E_COMPILE_CACHE")
    if value is not None and value.strip().lower() in _OFF:
        return None
    path = pathlib.Path(value).expanduser() if value else default_dir()
    size = os.environ.get("S2E_COMPILE_CACHE_GB", "8")
    try:
        gb = float(size)
    except ValueError:
        gb = -1.0
    if not gb >= 0:
        raise ValueError(f"S2E_COMPILE_CACHE_GB={size!r}: give a size in GB (0: no limit)")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:              # a read-only home: run without the cache
        print(f"s2e: compile cache off ({path}: {e.strerror})", file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    try:
        import filelock  # noqa: F401 - jax needs it to evict

        if gb > 0:
            jax.config.update("jax_compilation_cache_max_size", int(gb * 2**30))
    except ImportError:
        pass
    return str(path)
