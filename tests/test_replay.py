"""``s2e replay``: an exported policy open loop on GNM footage (tiny policy, tiny footage)."""

from __future__ import annotations

import json

import imageio.v2 as imageio
import numpy as np
import pytest

from s2e_jax import cli
from s2e_jax.replay import ReplayConfig, future_in_robot_frame, path_metrics, project_ground, run
from tests.test_converters import write_gnm_traj

# recon: 0.25 m spacing, 4 Hz; 0.3 m per 4 Hz sample along +x (the helper's default poses)


def _cfg(tmp_path, policy, src, **kw) -> ReplayConfig:
    return ReplayConfig(policy=policy, src=str(src), out_dir=str(tmp_path / "runs"), scale=2,
                        **kw)


def test_future_straight_and_yawed():
    n = 8
    pos = np.stack([np.arange(n, dtype=float), np.zeros(n)], -1)        # 1 m per step, +x
    path, goal = future_in_robot_frame(pos, np.zeros(n), horizon=3, goal_steps=2)
    assert path.shape == (5, 3, 2) and goal.shape == (5, 2)
    np.testing.assert_allclose(path[0], [[1, 0], [2, 0], [3, 0]], atol=1e-12)
    np.testing.assert_allclose(goal, np.tile([2.0, 0.0], (5, 1)), atol=1e-12)
    # heading +y (yaw 90 deg) and moving along +y: a point 1 m ahead is (1, 0)
    pos_y = np.stack([np.zeros(n), np.arange(n, dtype=float)], -1)
    path, goal = future_in_robot_frame(pos_y, np.full(n, np.pi / 2), horizon=3, goal_steps=1)
    np.testing.assert_allclose(path[2], [[1, 0], [2, 0], [3, 0]], atol=1e-12)
    np.testing.assert_allclose(goal[0], [1, 0], atol=1e-12)
    # heading +y but the world point at +x lies to the robot's right (y < 0)
    pos_r = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    path, _ = future_in_robot_frame(pos_r, np.full(3, np.pi / 2), horizon=1, goal_steps=1)
    np.testing.assert_allclose(path[0, 0], [0, -1], atol=1e-12)
    # too short: no frame has a recorded future
    path, goal = future_in_robot_frame(pos[:3], np.zeros(3), horizon=3, goal_steps=3)
    assert path.shape == (0, 3, 2) and goal.shape == (0, 2)


def test_path_metrics_hand_checked():
    gt = np.array([[[1.0, 0.0], [2.0, 0.0]]])                                # [1, T=2, 2]
    wps = np.stack([gt[0] + [0.0, 1.0], gt[0] + [0.0, 0.5], gt[0] * 0])[None]  # [1, 3, 2, 2]
    w = np.array([[0.7, 0.2, 0.1]])
    m = path_metrics(wps, w, gt, spacing=0.25)
    np.testing.assert_allclose(m["min_ade_m"], [0.5], atol=1e-6)
    np.testing.assert_allclose(m["min_fde_m"], [0.5], atol=1e-6)
    np.testing.assert_allclose(m["ade_top1_m"], [1.0], atol=1e-6)            # the 0.7 mode
    # end-point errors 1.0 / 0.5 / 2.0 m = 4 / 2 / 8 spacings: no hit at 0.5/1/2 spacings
    assert m["map"] == 0.0
    assert path_metrics(wps, w, gt, spacing=1.0)["map"] > 0.0                # 0.5 m: hits


def test_project_ground_centre_and_sides():
    uv, ok = project_ground(np.array([[2.0, 0.0], [2.0, 1.0], [2.0, -1.0], [-1.0, 0.0]]),
                            (64, 64), height_m=0.5, pitch_deg=0.0, fov_deg=90.0)
    assert ok.tolist() == [True, True, True, False]
    assert uv[0, 0] == pytest.approx(32) and uv[0, 1] > 32                   # below horizon
    assert uv[1, 0] < 32 < uv[2, 0]                                          # left is left


@pytest.mark.slow   # job-level: `s2e replay` end to end
def test_replay_job(tmp_path, exported, capsys):
    path, _ = exported
    src = tmp_path / "recon"
    src.mkdir()
    write_gnm_traj(src, "a", 12)                      # 12 samples at 4 Hz: 14 steps at 5 Hz
    yaw = np.full(10, np.pi / 2)
    write_gnm_traj(src, "b", 10, position=np.stack([np.zeros(10), 0.3 * np.arange(10)], -1),
                   yaw=yaw)
    write_gnm_traj(src, "short", 3)
    res = run(_cfg(tmp_path, path, src))
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].startswith("replay: 2 trajectories") and "minADE" in out[-1]
    horizon = res["horizon"]
    assert horizon == 4 and res["goal_steps"] == 4
    assert [r["name"] for r in res["rejected"]] == ["recon/short"]
    run_dir = tmp_path / "runs"
    (folder,) = run_dir.iterdir()
    saved = json.loads((folder / "metrics.json").read_text())
    assert saved["overall"] == res["overall"]
    # 4 Hz x 12 samples = 2.75 s -> 14 steps at 5 Hz, minus the horizon: 10 frames
    expected = {"recon/a": 14 - horizon, "recon/b": 12 - horizon}
    for name, n in expected.items():
        row = res["trajectories"][name]
        assert row["frames"] == n
        for k in ("min_ade_m", "min_fde_m", "ade_top1_m", "map"):
            assert np.isfinite(row[k]), (name, k)
        assert row["min_ade_m"] <= row["ade_top1_m"] + 1e-5      # float32 minADE
        frames = imageio.mimread(folder / row["video"])
        assert len(frames) == n and frames[0].shape == (2 * 24, 2 * 32, 3)
        pred = np.load(folder / name.split("/")[1] / "predictions.npz")
        assert pred["waypoints"].shape == (n, 4, horizon, 2)
        assert pred["mode_weights"].shape == (n, 4)
        # the recorded future of the straight trajectories is straight ahead in the robot frame
        np.testing.assert_allclose(pred["path"][..., 1], 0.0, atol=1e-9)
        np.testing.assert_allclose(pred["path"][:, 0, 0], 0.3 * 4 / 5, atol=1e-9)
        np.testing.assert_allclose(pred["goal"], np.tile([0.3 * 4 / 5 * 4, 0.0], (n, 1)),
                                   atol=1e-9)
    assert res["overall"]["frames"] == sum(expected.values())


def test_replay_one_folder_via_cli(tmp_path, exported, capsys):
    path, _ = exported
    traj = write_gnm_traj(tmp_path, "one", 9)
    assert cli.main(["replay", "--policy", path, str(traj), f"out_dir={tmp_path / 'r'}",
                     "video=false", "goal_steps=2", "goal=both"]) == 0
    (folder,) = (tmp_path / "r").iterdir()
    res = json.loads((folder / "metrics.json").read_text())
    assert list(res["trajectories"]) == ["recon/one"] and res["goal_steps"] == 2
    # 9 samples at 4 Hz = 2 s: 11 steps at 5 Hz, 7 with a 4-step future
    assert res["goal"] == "both" and res["trajectories"]["recon/one"]["frames"] == 11 - 4
    assert not (folder / "one" / "replay.mp4").exists()
    assert "replay: 1 trajectories" in capsys.readouterr().out


def test_replay_bad_input(tmp_path, exported, capsys):
    path, _ = exported
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="no GNM trajectory folders"):
        run(_cfg(tmp_path, path, empty))
    with pytest.raises(FileNotFoundError, match="nowhere"):
        run(_cfg(tmp_path, path, tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="missing.msgpack"):
        run(_cfg(tmp_path, str(tmp_path / "missing.msgpack"), empty))
    (empty / "x").mkdir()                                  # a folder without traj_data.pkl
    with pytest.raises(ValueError, match="missing traj_data.pkl"):
        run(_cfg(tmp_path, path, empty))
    assert cli.main(["replay", "--policy", path, str(tmp_path / "nowhere"),
                     f"out_dir={tmp_path / 'r'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nowhere" in err[0] and err[0].startswith("s2e replay: error:")
