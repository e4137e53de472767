"""K-means anchors, simulator collection and data inspection at a tiny size."""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

from s2e_jax import cli
from s2e_jax.data import anchors, collect, inspect, shards
from s2e_jax.data.record import Trajectory


def _line(n, yaw, speed=1.0, spacing=0.25, name="t"):
    """Straight motion at ``speed`` m/s along heading ``yaw``, 5 Hz."""
    s = np.arange(n) * speed * 0.2
    pos = np.stack([s * np.cos(yaw), s * np.sin(yaw)], -1)
    frames = np.full((n, 16, 16, 3), 120, np.uint8)
    return Trajectory(positions=pos, yaw=np.full(n, yaw), timestamps=np.arange(n) * 0.2,
                      frames=frames, dataset="synthetic", spacing=spacing, name=name)


def test_normalised_waypoints_hand_values(tmp_path):
    shards.convert([_line(15, 0.7)], tmp_path / "s")
    idx = shards.ShardReader(tmp_path / "s").index
    wps = anchors.normalised_waypoints(idx, horizon=10)
    assert wps.shape == (5, 10, 2)                  # t = 0..4 have 10 future steps
    # heading-aligned straight line: waypoint k is (k+1) * 0.2 m / 0.25 m ahead, no lateral
    np.testing.assert_allclose(wps[0, :, 0], (np.arange(10) + 1) * 0.8, atol=1e-4)
    np.testing.assert_allclose(wps[..., 1], 0.0, atol=1e-4)


def _arc(n, rate, speed=1.0, spacing=0.25, name="a"):
    """Constant speed ``speed`` m/s and yaw rate ``rate`` rad/s from the origin, 5 Hz."""
    yaw = np.arange(n) * rate * 0.2
    step = speed * 0.2 * np.stack([np.cos(yaw), np.sin(yaw)], -1)
    pos = np.concatenate([np.zeros((1, 2)), np.cumsum(step[:-1], 0)])
    return Trajectory(positions=pos, yaw=yaw, timestamps=np.arange(n) * 0.2,
                      frames=np.full((n, 16, 16, 3), 120, np.uint8), dataset="synthetic",
                      spacing=spacing, name=name)


def test_trajectory_shapes_hand_values():
    # straight steps of 0.8 spacing units: velocity scale 0.8, shape k * 1.0
    w = np.stack([(np.arange(10) + 1) * 0.8, np.zeros(10)], -1)[None]
    np.testing.assert_allclose(anchors.trajectory_shapes(w)[0, :, 0], np.arange(10) + 1.0)
    # a standing robot (scale 0) is divided by V_MIN, not by zero
    assert np.isfinite(anchors.trajectory_shapes(np.zeros((1, 10, 2)))).all()


def test_oracle_discrete_hits_end_points_when_scale_is_not_one(tmp_path):
    """Anchors live in the loss's shape space: with the assigned anchor and the true velocity
    scale, a Discrete model reproduces the end points of RECON-like data (velocity scale 0.8,
    eight turn rates). Waypoint-space anchors (radius 8 here) miss them by about 2 units."""
    import jax.numpy as jp

    from s2e_jax import losses

    rates = np.linspace(-0.6, 0.6, 8)
    trajs = [_arc(14, r, speed=1.0, name=f"a{i}") for i, r in enumerate(rates)]
    shards.convert(trajs, tmp_path / "s")
    cfg = anchors.AnchorConfig(sources=(str(tmp_path / "s"),), num_anchors=8, iters=50,
                               out=str(tmp_path / "s" / "a.npz"))
    a = anchors.load(anchors.run(cfg))
    assert str(a["space"]) == "shape"
    wps = anchors.normalised_waypoints(shards.ShardReader(tmp_path / "s").index, 10)
    scale = np.linalg.norm(np.diff(np.concatenate([np.zeros((len(wps), 1, 2)), wps], 1),
                                   axis=1), axis=-1).mean(-1)
    np.testing.assert_allclose(scale, 0.8, atol=1e-4)
    # anchors at the shape end points: 10 steps of length 1 along an arc, radius < 10
    assert np.all(np.linalg.norm(a["end"], axis=-1) > 9.0)

    def oracle_fde(end):
        h = losses.assign_modes(jp.asarray(end), losses.target_shape(jp.asarray(wps),
                                                                     jp.asarray(scale)))
        out = {"mean": jp.zeros((1, len(wps), 8, 10, 2)),
               "scale": jp.broadcast_to(jp.asarray(scale)[None, :, None], (1, len(wps), 8)),
               "logits": 10.0 * jax.nn.one_hot(h, 8)[None]}
        traj, probs = losses.predicted_trajectories(out, jp.asarray(end), "discrete")
        return np.asarray(losses.min_ade_fde(traj, probs, jp.asarray(wps), k=1)[1])

    assert oracle_fde(a["end"]).max() < 0.05
    waypoint_space = np.asarray(a["end"]) * 0.8       # the old anchors: K-means of w, not s
    assert oracle_fde(waypoint_space).mean() > 1.0


def test_waypoint_space_anchor_file_is_refused(tmp_path):
    np.savez(tmp_path / "old.npz", end=np.zeros((4, 2)), start=np.zeros((4, 2)),
             count=np.ones(4))
    with pytest.raises(ValueError, match="old.npz.*s2e anchors"):
        anchors.load(tmp_path / "old.npz")


def test_kmeans_recovers_separated_clusters():
    rng = np.random.default_rng(0)
    true = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    x = np.concatenate([c + 0.1 * rng.normal(size=(200, 2)) for c in true])
    c, labels = anchors.kmeans(x, 3, 50, seed=1)
    found = c[np.argsort(c[:, 0] * 100 + c[:, 1])]
    want = true[np.argsort(true[:, 0] * 100 + true[:, 1])]
    np.testing.assert_allclose(found, want, atol=0.05)
    assert sorted(np.bincount(labels).tolist()) == [200, 200, 200]
    with pytest.raises(ValueError, match="exceeds"):
        anchors.kmeans(x[:2], 3, 5, 0)


def test_anchor_command_writes_npz_and_plot(tmp_path):
    trajs = [_line(30, yaw, speed=v, name=f"t{i}") for i, (yaw, v) in
             enumerate([(0.0, 1.0), (0.5, 1.2), (-0.4, 0.6), (1.0, 1.4)])]
    shards.convert(trajs, tmp_path / "s")
    assert cli.main(["anchors", "sources=" + str(tmp_path / "s"), "num_anchors=4"]) == 0
    a = anchors.load(tmp_path / "s" / "anchors-4.npz")
    assert a["end"].shape == (4, 2) and a["start"].shape == (4, 2) and a["count"].sum() == 80
    # straight lines: every end point is 10 steps of the sample's speed along x
    assert (a["end"][:, 0] > 0).all()
    assert (tmp_path / "s" / "anchors-4.png").stat().st_size > 1000
    with pytest.raises(FileNotFoundError, match="s2e anchors"):
        anchors.load(tmp_path / "nope.npz")


def test_inspect_counts(tmp_path, capsys):
    shards.convert([_line(11, 0.0), _line(21, 0.0, name="b"), ("bad", "unreadable")],
                   tmp_path / "s", max_reject_fraction=0.5)
    s = inspect.stats(str(tmp_path / "s"))
    assert s["trajectories"] == 2 and s["frames"] == 32 and s["rejected"] == 1
    assert s["datasets"]["synthetic"]["seconds"] == pytest.approx(6.0)
    assert s["datasets"]["synthetic"]["mean_speed"] == pytest.approx(1.0, rel=1e-4)
    assert cli.main(["data", "inspect", str(tmp_path / "s")]) == 0
    assert "2 trajectories" in capsys.readouterr().out


@pytest.mark.slow
def test_collect_tiny(tmp_path):
    cfg = dataclasses.replace(collect.presets()["tiny"], out=str(tmp_path / "sim"))
    manifest = collect.run(cfg)
    r = shards.ShardReader(tmp_path / "sim")
    assert manifest["num_trajectories"] + manifest["num_rejected"] == 2
    assert r.num_trajectories >= 1
    frame = r.frame(0)
    assert frame.shape == (32, 32, 3) and len(np.unique(frame.reshape(-1, 3), axis=0)) > 4
    steps = np.diff(r.index["timestamps"][: int(r.offsets[1])])
    np.testing.assert_allclose(steps, 0.2, atol=1e-6)
    speed = np.linalg.norm(np.diff(r.index["positions"][: int(r.offsets[1])], axis=0), axis=-1)
    assert 0.3 < speed.mean() / 0.2 < 1.6                # competent driving, m/s
    # a second collect into the same folder refuses to overwrite
    with pytest.raises(shards.ShardError, match="already holds"):
        collect.run(cfg)
    meta = json.loads((tmp_path / "sim" / "MANIFEST.json").read_text())
    assert meta["source"] == "s2e collect" and meta["robot"] == "wheeled"


@pytest.mark.slow
def test_collect_with_the_quadruped(tmp_path):
    """robot=quadruped: the expert drives the quadruped; records name it; its camera sits
    lower than the wheeled robot's, so the first frames differ."""
    base = dataclasses.replace(collect.presets()["tiny"], episodes_per_task=1, worlds=1)
    frames = {}
    for robot in ("wheeled", "quadruped"):
        out = tmp_path / robot
        manifest = collect.run(dataclasses.replace(base, robot=robot, out=str(out)))
        assert manifest["num_trajectories"] == 1
        r = shards.ShardReader(out)
        assert r.dataset_of(0) == f"sim_{robot}"
        frames[robot] = r.frame(0)
    assert not np.array_equal(frames["wheeled"], frames["quadruped"])


def test_positional_arguments():
    cmd = next(c for c in cli.COMMANDS if c.name == "data inspect")
    assert cli.split_positional(cmd, ["/x", "--verify", "false"]) == ["src=/x", "--verify",
                                                                        "false"]
    with pytest.raises(cli.config_lib.ConfigError, match="unexpected argument"):
        cli.split_positional(cmd, ["/x", "/y"])


def test_bench_data_tiny(tmp_path):
    from s2e_jax.data import bench

    cfg = dataclasses.replace(bench.presets()["tiny"], out_dir=str(tmp_path))
    rows = bench.run(cfg)
    assert [r["frames"] for r in rows] == ["decode", "index"]
    assert all(r["samples_per_s"] > 0 and r["batch_size"] == 8 for r in rows)


def test_lapse_segments_hand_values():
    """Cuts before every lapse action: no segment's future poses hold a lapse."""
    f, t = False, True
    assert collect.segments(np.array([f, f, t, t, t, f, f, f])) == [(0, 2), (2, 3), (3, 4),
                                                                    (4, 8)]
    assert collect.segments(np.array([t, f, f])) == [(0, 3)]
    assert collect.segments(np.zeros(5, bool)) == [(0, 5)]


@pytest.mark.parametrize("override,match", [({"lapse": 1.0}, "lapse=1.0"),
                                            ({"lapse_steps": 0}, "lapse_steps=0"),
                                            ({"lapse": 0.1, "policy": "p.msgpack"}, "policy=")])
def test_collect_refuses_bad_lapse_settings(tmp_path, override, match):
    cfg = dataclasses.replace(collect.presets()["tiny"], out=str(tmp_path / "sim"), **override)
    with pytest.raises(ValueError, match=match):
        collect.run(cfg)
    assert not (tmp_path / "sim").exists()
