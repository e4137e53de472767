"""``mujoco.mjx`` without the lines it prints to stdout when the optional Warp backend is not
installed ("Failed to import warp: No module named 'warp'", mujoco/mjx/warp/__init__.py).
This stack runs MJX's JAX backend only, and the CLI's stdout is for its own output. Import
``mjx`` from here, and this module before ``brax`` (which imports ``mujoco.mjx`` too); any
other line the import prints goes to stderr."""

from __future__ import annotations

import contextlib
import io
import sys

_ABSENT = ("Failed to import warp: No module named",
           "Failed to import mujoco_warp: No module named")


def _import_quietly():
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        from mujoco import mjx
    for line in out.getvalue().splitlines():
        if not line.startswith(_ABSENT):
            print(line, file=sys.stderr)
    return mjx


mjx = _import_quietly()
