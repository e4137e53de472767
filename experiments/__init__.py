"""Launchable experiments; each file carries its launch command in its docstring."""

from __future__ import annotations

import pathlib
from typing import Any


def report(cfg: Any, filename: str, text: str, extras: dict[str, str] | None = None) -> str:
    """Write ``text`` (markdown) as ``filename`` in a new run folder ``cfg.out_dir/cfg.name-*``
    beside the config, print it, and copy it to ``cfg.out`` when set (parents made).

    ``extras`` (file name -> text) go into the run folder too, and beside ``cfg.out`` under
    its stem with the extra's suffix. Returns ``text``."""
    from s2e_jax.run import Run

    body = text if text.endswith("\n") else text + "\n"
    extras = extras or {}
    with Run(cfg.out_dir, cfg.name, cfg, tensorboard=False) as run_:
        run_.path(filename).write_text(body)
        for name, extra in extras.items():
            run_.path(name).write_text(extra)
    print(text)
    if cfg.out:
        out = pathlib.Path(cfg.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(body)
        for name, extra in extras.items():
            out.with_suffix(pathlib.Path(name).suffix).write_text(extra)
    return text
