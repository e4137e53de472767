"""experiments/path_tracking.py: the path follower by hand, and a tiny run end to end."""

from __future__ import annotations

import dataclasses
import json

import jax.numpy as jp
import numpy as np
import pytest

from envs import scene as scene_lib
from experiments import path_tracking as pt
from s2e_jax.config import ConfigError

STRAIGHT = jp.stack([jp.linspace(0.0, 10.0, 11), jp.zeros(11)], -1)   # along +x, 1 m apart


def test_follower_points_ahead_of_the_projection_in_the_robot_frame():
    # robot 0.5 m left of the path at x = 1: points at x = 1.5, 2, 2.5 on the path
    got = pt.follower(STRAIGHT, jp.array([1.0, 0.5]), jp.array(0.0), 3, 0.5)
    np.testing.assert_allclose(got, [[0.5, -0.5], [1.0, -0.5], [1.5, -0.5]], atol=1e-6)
    # the same robot facing +y: ahead of it is -x in the world, the path on its right
    got = pt.follower(STRAIGHT, jp.array([1.0, 0.5]), jp.array(np.pi / 2), 3, 0.5)
    np.testing.assert_allclose(got, [[-0.5, -0.5], [-0.5, -1.0], [-0.5, -1.5]], atol=1e-6)
    # past the end the points stay at the end
    got = pt.follower(STRAIGHT, jp.array([9.8, 0.0]), jp.array(0.0), 2, 0.5)
    np.testing.assert_allclose(got, [[0.2, 0.0], [0.2, 0.0]], atol=1e-6)


def test_point_at_an_l_shaped_path():
    path = jp.array([[0.0, 0.0], [2.0, 0.0], [2.0, 3.0]])
    np.testing.assert_allclose(scene_lib.path_point_at(path, jp.array([0.0, 1.0, 3.0, 9.0])),
                               [[0, 0], [1, 0], [2, 1], [2, 3]], atol=1e-6)


def test_bad_config_is_refused_before_anything_runs(tmp_path):
    with pytest.raises(ConfigError, match="robots"):
        pt.run(pt.PathTrackingConfig(robots=("tank",), out_dir=str(tmp_path)))
    with pytest.raises(ConfigError, match="positive"):
        pt.run(pt.PathTrackingConfig(speed=0.0, out_dir=str(tmp_path)))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_tiny_run_follows_the_routes(tmp_path):
    """The wheeled robot on the first 1.5 m of two held-out routes: it finishes both, within
    a few centimetres of the path, and the table and JSON are written."""
    cfg = pt.presets()["tiny"]
    rows = pt.run(dataclasses.replace(cfg, out_dir=str(tmp_path), out=str(tmp_path / "t.md")))
    (row,) = rows
    assert row["robot"] == "wheeled" and row["finished"] == 1.0
    assert row["fell"] == 0.0 and row["offwalk"] == 0.0
    assert 0.0 < row["rms_lateral_m"] < 0.15 and row["p95_lateral_m"] >= row["rms_lateral_m"] / 2
    assert 0.2 < row["speed_made_good"] < 1.5 * cfg.speed   # corners cut: above speed
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert json.loads((run_dir / "tracking.json").read_text()) == rows
    assert "| wheeled | ideal |" in (tmp_path / "t.md").read_text()
