"""The installable package lists every Python package of the repository."""

from __future__ import annotations

import pathlib
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_every_package_is_installed():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {str(p.parent.relative_to(ROOT)).replace("/", ".")
             for top in ("s2e_jax", "envs", "experiments")
             for p in (ROOT / top).rglob("__init__.py")}
    assert found <= listed, f"missing from pyproject packages: {sorted(found - listed)}"
    assert cfg["package-dir"]["envs.assets"] == "assets"
    assert (ROOT / "assets" / "wheeled_robot.xml").is_file()


def test_importing_the_physics_prints_nothing_to_stdout():
    """mujoco.mjx prints two lines to stdout when the optional Warp backend is absent (as it
    is here); envs/_mjx.py drops them, so a CLI's stdout carries only its own output. A
    fresh interpreter per first import (the print happens once): the sidewalk envs (mjx)
    and the locomotion job (brax, which imports mjx too)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    for module in ("envs.sidewalk", "s2e_jax.locomotion"):
        out = subprocess.run([sys.executable, "-c", f"import {module}"], env=env,
                             capture_output=True, text=True, check=True)
        assert out.stdout == "", (module, out.stdout)
        assert "Failed to import warp" not in out.stderr, module
