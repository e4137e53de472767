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
