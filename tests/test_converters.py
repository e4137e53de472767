"""Dataset converters (GNM folders, RECON HDF5) into shards, the dataset table, and the
failure modes of ShardReader. Fixtures are written in the real source layouts."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pickle

import cv2
import h5py
import numpy as np
import pytest

from s2e_jax.data import shards
from s2e_jax.data.datasets import BUILTIN, DatasetInfo, dataset_info, load_table
from s2e_jax.data.gnm import iter_gnm
from s2e_jax.data.recon import iter_recon
from s2e_jax.data.record import Trajectory, resample
from s2e_jax.data.shards import ConversionError, ShardError, ShardReader, convert

H, W = 24, 32
RED = (220, 30, 30)       # RGB; BGR/RGB swaps would turn it blue
GREEN = (30, 200, 40)


def frames_at_5hz(t_src: int, rate: float = 4.0) -> int:
    """Frames after resampling ``t_src`` samples at ``rate`` Hz to 5 Hz, by hand."""
    return int(np.floor((t_src - 1) / rate * 5 + 1e-9)) + 1


def solid(rgb, h=H, w=W) -> np.ndarray:
    return np.broadcast_to(np.asarray(rgb, np.uint8), (h, w, 3)).copy()


def jpeg(rgb, h=H, w=W) -> bytes:
    ok, buf = cv2.imencode(".jpg", solid(rgb, h, w)[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return buf.tobytes()


def colour_a(i: int):
    """Per-frame colour of trajectory ``a``, so the nearest-frame choice is visible."""
    return (20 * i + 10, 100, 230 - 20 * i)


def pose_a(i):
    """Positions of trajectory ``a``: x linear, y quadratic (interpolation is visible)."""
    i = np.asarray(i, np.float64)
    return np.stack([0.25 * i, 0.1 * i**2], -1)


def yaw_a(i):
    return 3.0 + 0.1 * np.asarray(i, np.float64)     # crosses +pi, stored unwrapped


def write_gnm_traj(root, name, n, colour=RED, position=None, yaw=None, size=(H, W),
                   pkl=True, n_images=None):
    d = root / name
    d.mkdir(parents=True)
    for i in range(n if n_images is None else n_images):
        c = colour(i) if callable(colour) else colour
        assert cv2.imwrite(str(d / f"{i}.jpg"), solid(c, *size)[..., ::-1])
    if pkl:
        position = np.stack([0.3 * np.arange(n), np.zeros(n)], -1) if position is None \
            else position
        yaw = np.zeros(n) if yaw is None else yaw
        with open(d / "traj_data.pkl", "wb") as f:
            pickle.dump({"position": np.asarray(position), "yaw": np.asarray(yaw)}, f)
    return d


GOOD = {"a": 9, "b": 6, "c": 12}


@pytest.fixture
def gnm_src(tmp_path):
    """3 good GNM trajectories and 6 bad ones, in the visualnav-transformer layout."""
    root = tmp_path / "go_stanford"
    root.mkdir()
    write_gnm_traj(root, "a", 9, colour=colour_a, position=pose_a(np.arange(9)),
                   yaw=yaw_a(np.arange(9)))
    write_gnm_traj(root, "b", 6, colour=GREEN)
    write_gnm_traj(root, "c", 12, colour=RED)
    write_gnm_traj(root, "bad_nopkl", 5, pkl=False)
    write_gnm_traj(root, "bad_mismatch", 5, yaw=np.zeros(4))
    d = write_gnm_traj(root, "bad_jpg", 5)
    (d / "3.jpg").write_bytes(b"\xff\xd8 this is not a JPEG")
    pos = np.stack([0.3 * np.arange(5), np.zeros(5)], -1)
    pos[2, 1] = np.nan
    write_gnm_traj(root, "bad_nan", 5, position=pos)
    write_gnm_traj(root, "bad_images", 6, n_images=4)
    d = write_gnm_traj(root, "bad_pickle", 5)
    (d / "traj_data.pkl").write_bytes(b"not a pickle")
    (root / "notes.txt").write_text("stray files next to the folders are ignored")
    return root


EXPECTED_REJECTS = {
    "go_stanford/bad_nopkl": "missing traj_data.pkl",
    "go_stanford/bad_mismatch": "length mismatch: 5 positions but 4 yaw",
    "go_stanford/bad_jpg": "3.jpg",
    "go_stanford/bad_nan": "non-finite values in positions",
    "go_stanford/bad_images": "4 images but 6 poses; missing 4.jpg, 5.jpg",
    "go_stanford/bad_pickle": "unreadable traj_data.pkl",
}


def read_rejects(dst):
    return [json.loads(line) for line in (dst / "rejects.jsonl").read_text().splitlines()]


# --------------------------------------------------------------------------- GNM


def test_iter_gnm_reads_real_layout(gnm_src):
    items = list(iter_gnm(gnm_src, "go_stanford"))
    names = [it[0] if isinstance(it, tuple) else it.name for it in items]
    assert names == sorted(names) and len(names) == 9
    assert names == [it[0] if isinstance(it, tuple) else it.name
                     for it in iter_gnm(gnm_src, "go_stanford")]       # deterministic
    a = next(it for it in items if not isinstance(it, tuple) and it.name.endswith("/a"))
    assert a.dataset == "go_stanford" and a.spacing == pytest.approx(0.12)
    assert a.frames.shape == (9, H, W, 3) and a.frames.dtype == np.uint8
    np.testing.assert_allclose(a.timestamps, np.arange(9) / 4.0)
    np.testing.assert_allclose(a.positions, pose_a(np.arange(9)))
    assert np.abs(a.yaw).max() <= np.pi                                 # wrapped
    np.testing.assert_allclose(np.cos(a.yaw), np.cos(yaw_a(np.arange(9))), atol=1e-12)
    np.testing.assert_allclose(a.frames[0, 5, 5], colour_a(0), atol=6)
    # the bad ones that cannot even be read are (name, reason) tuples, not exceptions
    bad = dict(it for it in items if isinstance(it, tuple))
    assert set(bad) == set(EXPECTED_REJECTS) - {"go_stanford/bad_nan"}


def test_convert_gnm(gnm_src, tmp_path):
    dst = tmp_path / "shards"
    m = convert(iter_gnm(gnm_src, "go_stanford"), dst, max_reject_fraction=0.9,
                frames_per_shard=8)
    n_frames = {k: frames_at_5hz(t) for k, t in GOOD.items()}
    assert n_frames == {"a": 11, "b": 7, "c": 14}                   # 2.0 s, 1.25 s, 2.75 s
    assert m["num_trajectories"] == 3 and m["num_rejected"] == 6
    assert m["num_frames"] == sum(n_frames.values()) == 32
    assert m["image_size"] == [H, W] and m["datasets"] == {"go_stanford": 3}

    rejects = read_rejects(dst)
    assert sorted(r["trajectory"] for r in rejects) == sorted(EXPECTED_REJECTS)
    for r in rejects:
        assert EXPECTED_REJECTS[r["trajectory"]] in r["reason"], r

    # manifest: every file listed with its true sha256 and size
    assert sorted(m["files"]) == sorted(p.name for p in dst.iterdir()
                                        if p.name != "MANIFEST.json")
    for name, meta in m["files"].items():
        data = (dst / name).read_bytes()
        assert meta == {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    assert len(list(dst.glob("frames-*.array_record"))) == 4       # 32 frames / 8

    r = ShardReader(dst)
    assert r.num_trajectories == 3 and r.num_frames == 32
    names = list(r.index["traj_names"])
    assert names == ["go_stanford/a", "go_stanford/b", "go_stanford/c"]
    assert np.diff(r.offsets).tolist() == [11, 7, 14]
    assert r.dataset_of(1) == "go_stanford"
    np.testing.assert_allclose(r.index["traj_spacing"], 0.12)

    # poses of "a" at the 5 Hz times, checked by hand (source at 4 Hz: t = i / 4)
    s, e = r.offsets[0], r.offsets[1]
    pos, yaw, ts = r.index["positions"][s:e], r.index["yaw"][s:e], r.index["timestamps"][s:e]
    np.testing.assert_allclose(ts, np.arange(11) * 0.2, atol=1e-9)
    # t = 0.6 s is source index 2.4: x = 0.25 * 2.4 = 0.6, y = 0.1 * (4 + 0.4 * (9 - 4)) = 0.6
    np.testing.assert_allclose(pos[3], [0.6, 0.6], atol=1e-6)
    # t = 0.2 s is index 0.8: x = 0.2, y = 0.1 * 0.8 * 1 = 0.08
    np.testing.assert_allclose(pos[1], [0.2, 0.08], atol=1e-6)
    # general: linear interpolation of the source poses
    src_t = np.arange(9) / 4.0
    src = pose_a(np.arange(9))
    np.testing.assert_allclose(pos, np.stack([np.interp(ts, src_t, src[:, k])
                                              for k in range(2)], -1), atol=1e-5)
    # yaw 3.0 + 0.1 * 2.4 = 3.24 crosses pi: wrapped to 3.24 - 2 pi, not averaged badly
    np.testing.assert_allclose(yaw[3], 3.24 - 2 * np.pi, atol=1e-5)
    assert np.abs(r.index["yaw"]).max() <= np.pi + 1e-6

    # frames: right size, right colour, nearest source frame in time
    for k, src_i in [(0, 0), (1, 1), (2, 2), (5, 4), (10, 8)]:   # t = 0.2 k -> round(0.8 k)
        img = r.frame(int(s + k))
        assert img.shape == (H, W, 3) and img.dtype == np.uint8
        np.testing.assert_allclose(img.mean((0, 1)), colour_a(src_i), atol=6)
    np.testing.assert_allclose(r.frame(int(r.offsets[1])).mean((0, 1)), GREEN, atol=6)
    np.testing.assert_allclose(r.frame(int(r.offsets[3] - 1)).mean((0, 1)), RED, atol=6)
    r.close()


def test_gnm_image_size_and_mixed_sizes(tmp_path):
    root = tmp_path / "scand"
    write_gnm_traj(root, "small", 5, colour=RED)
    write_gnm_traj(root, "big", 5, colour=GREEN, size=(48, 64))
    # without image_size the second size is quarantined by the writer
    m = convert(iter_gnm(root, "scand"), tmp_path / "s1", max_reject_fraction=0.5)
    assert m["num_trajectories"] == 1 and m["num_rejected"] == 1
    assert "frame size" in read_rejects(tmp_path / "s1")[0]["reason"]
    # with image_size both are resized
    m = convert(iter_gnm(root, "scand", image_size=(16, 20)), tmp_path / "s2")
    assert m["num_trajectories"] == 2 and m["image_size"] == [16, 20]
    r = ShardReader(tmp_path / "s2")
    assert m["num_frames"] == 2 * frames_at_5hz(5) == 12
    np.testing.assert_allclose(r.frame(0).mean((0, 1)), GREEN, atol=6)   # "big" sorts first
    assert r.frame(0).shape == (16, 20, 3)


def test_gnm_rate_override_and_table(tmp_path):
    root = tmp_path / "mine"
    write_gnm_traj(root, "t", 9)
    table = tmp_path / "table.json"
    table.write_text(json.dumps({"my_robot": {"spacing": 0.5, "rate_hz": 2.0}}))
    (t,) = iter_gnm(root, "my_robot", table_path=table)
    assert t.spacing == 0.5 and t.duration == pytest.approx(4.0)         # 8 steps at 2 Hz
    (t,) = iter_gnm(root, "my_robot", table_path=table, rate_hz=8.0)
    assert t.duration == pytest.approx(1.0)
    m = convert(iter_gnm(root, "my_robot", table_path=table), tmp_path / "s")
    assert m["num_frames"] == frames_at_5hz(9, rate=2.0) == 21


def test_gnm_config_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown dataset 'nope'.*recon"):
        iter_gnm(tmp_path, "nope")
    with pytest.raises(ValueError, match="rate_hz"):
        iter_gnm(tmp_path, "scand", rate_hz=0)
    with pytest.raises(FileNotFoundError):
        iter_gnm(tmp_path / "missing", "scand")


def test_too_many_rejects_aborts(gnm_src, tmp_path):
    dst = tmp_path / "shards"
    with pytest.raises(ConversionError, match="6 of 9 trajectories rejected"):
        convert(iter_gnm(gnm_src, "go_stanford"), dst)              # default 20 %
    assert not (dst / "MANIFEST.json").exists()
    assert len(read_rejects(dst)) == 6                              # reasons kept
    with pytest.raises(ShardError, match="MANIFEST"):
        ShardReader(dst)


# --------------------------------------------------------------------------- RECON


def write_recon(path, n, step=0.25, colour=RED, images="vlen", corrupt=None, drop=None):
    """A RECON-layout HDF5 file: jackal/position [T, 3], jackal/yaw [T], images/rgb_left."""
    blobs = [jpeg(colour) for _ in range(n)]
    if corrupt is not None:
        blobs[corrupt] = b"\x00\x01garbage"
    with h5py.File(path, "w") as f:
        pos = np.stack([step * np.arange(n), 0.05 * np.arange(n), np.full(n, 0.3)], -1)
        if drop != "jackal/position":
            f["jackal/position"] = pos
        if drop != "jackal/yaw":
            f["jackal/yaw"] = np.linspace(-3.0, 3.0, n)
        if images == "vlen":            # how RECON stores them: vlen uint8 JPEG bytes
            ds = f.create_dataset("images/rgb_left", (n,), dtype=h5py.vlen_dtype(np.uint8))
            for i, b in enumerate(blobs):
                ds[i] = np.frombuffer(b, np.uint8)
        else:                           # fixed-length bytes
            f["images/rgb_left"] = np.array(blobs, dtype=f"S{max(map(len, blobs))}")
    return path


@pytest.fixture
def recon_src(tmp_path):
    root = tmp_path / "recon_release"
    root.mkdir()
    write_recon(root / "jackal_2019-08-02-16-23-30_0_r00.hdf5", 10)
    write_recon(root / "jackal_2019-08-02-16-23-30_1_r00.hdf5", 7, colour=GREEN,
                images="bytes")
    write_recon(root / "bad_decode.hdf5", 6, corrupt=2)
    write_recon(root / "bad_key.hdf5", 6, drop="jackal/yaw")
    (root / "bad_file.hdf5").write_bytes(b"this is not HDF5")
    (root / "README.txt").write_text("ignored")
    return root


def test_convert_recon(recon_src, tmp_path):
    dst = tmp_path / "shards"
    m = convert(iter_recon(recon_src, rate_hz=4.0), dst, max_reject_fraction=0.7)
    assert m["num_trajectories"] == 2 and m["datasets"] == {"recon": 2}
    assert m["num_frames"] == frames_at_5hz(10) + frames_at_5hz(7) == 12 + 8
    rejects = {r["trajectory"]: r["reason"] for r in read_rejects(dst)}
    assert set(rejects) == {"recon/bad_decode", "recon/bad_key", "recon/bad_file"}
    assert "images/rgb_left[2]" in rejects["recon/bad_decode"]
    assert "missing key jackal/yaw" in rejects["recon/bad_key"]
    assert "unreadable HDF5" in rejects["recon/bad_file"]
    r = ShardReader(dst)
    np.testing.assert_allclose(r.index["traj_spacing"], 0.25)
    # first file: x = 0.25 i, y = 0.05 i at t = i / 4; t = 0.6 s -> i = 2.4
    np.testing.assert_allclose(r.index["positions"][3], [0.6, 0.12], atol=1e-6)
    np.testing.assert_allclose(r.frame(0).mean((0, 1)), RED, atol=6)
    np.testing.assert_allclose(r.frame(int(r.offsets[1])).mean((0, 1)), GREEN, atol=6)
    assert r.frame(0).shape == (H, W, 3)


def test_recon_single_file_and_resize(recon_src):
    (t,) = iter_recon(recon_src / "jackal_2019-08-02-16-23-30_0_r00.hdf5", rate_hz=4.0,
                      image_size=(12, 16))
    assert isinstance(t, Trajectory) and t.name == "recon/jackal_2019-08-02-16-23-30_0_r00"
    assert t.frames.shape == (10, 12, 16, 3) and t.positions.shape == (10, 2)
    np.testing.assert_allclose(t.timestamps, np.arange(10) / 4.0)
    assert np.abs(t.yaw).max() <= np.pi


def test_recon_wrong_rate_rejected_naming_speed(recon_src, tmp_path):
    f = recon_src / "jackal_2019-08-02-16-23-30_0_r00.hdf5"
    # step |(0.25, 0.05)| = 0.2550 m; at 1000 Hz that is 255 m/s
    ((name, reason),) = iter_recon(f, rate_hz=1000.0)
    assert name == "recon/jackal_2019-08-02-16-23-30_0_r00"
    assert "implied median speed 255 m/s" in reason and "rate_hz=1000" in reason
    ((_, reason),) = iter_recon(f, rate_hz=0.1)                   # 0.0255 m/s: too slow
    assert "0.0255 m/s" in reason
    with pytest.raises(ConversionError):
        convert(iter_recon(recon_src, rate_hz=1000.0), tmp_path / "s")
    reasons = [r["reason"] for r in read_rejects(tmp_path / "s")]
    assert sum("implied median speed" in r for r in reasons) == 3   # the decodable ones too


# --------------------------------------------------------------------------- table


def test_dataset_table(tmp_path):
    assert dataset_info("recon") == DatasetInfo("recon", 0.25, 4.0)
    expected = {"recon": 0.25, "scand": 0.38, "go_stanford": 0.12, "tartan_drive": 0.72,
                "cory_hall": 0.06, "seattle": 0.35, "sacson": 0.255}
    assert {k: v.spacing for k, v in BUILTIN.items()} == expected
    with pytest.raises(ValueError, match="unknown dataset 'nope'") as e:
        dataset_info("nope")
    for name in expected:
        assert name in str(e.value)
    table = tmp_path / "t.json"
    table.write_text(json.dumps({"nope": {"spacing": 0.4, "rate_hz": 10},
                                 "scand": {"rate_hz": 3.0}}))
    assert dataset_info("nope", table) == DatasetInfo("nope", 0.4, 10.0)
    assert dataset_info("scand", table) == DatasetInfo("scand", 0.38, 3.0)
    assert len(load_table(table)) == len(BUILTIN) + 1
    for bad, match in [({"x": {"rate_hz": 3}}, "needs a 'spacing'"),
                       ({"x": {"spacing": -1}}, "positive"),
                       ({"x": {"spacing": 1, "hz": 3}}, "unknown keys"),
                       ([1, 2], "JSON object")]:
        table.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=match):
            dataset_info("x", table)
    table.write_text("{not json")
    with pytest.raises(ValueError, match="cannot read"):
        dataset_info("recon", table)


# --------------------------------------------------------------------------- ShardReader


def synthetic(n, name, colour=RED):
    return Trajectory(positions=np.stack([0.1 * np.arange(n), np.zeros(n)], -1),
                      yaw=np.zeros(n), timestamps=np.arange(n) * 0.2,
                      frames=np.stack([solid(colour)] * n), dataset="scand", spacing=0.38,
                      name=name)


@pytest.fixture
def shard_dir(tmp_path):
    dst = tmp_path / "shards"
    convert([synthetic(5, "t0"), synthetic(6, "t1")], dst, frames_per_shard=4)
    assert sorted(p.name for p in dst.glob("frames-*")) == [
        "frames-00000.array_record", "frames-00001.array_record", "frames-00002.array_record"]
    return dst


def test_reader_missing_shard(shard_dir):
    (shard_dir / "frames-00001.array_record").unlink()
    with pytest.raises(ShardError, match=r"frames-00001\.array_record: listed in the "
                                         r"manifest but missing"):
        ShardReader(shard_dir)


def test_reader_flipped_byte(shard_dir):
    p = shard_dir / "frames-00001.array_record"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(ShardError, match=r"frames-00001\.array_record: corrupt.*sha256"):
        ShardReader(shard_dir)


def test_reader_truncated_shard(shard_dir):
    p = shard_dir / "frames-00002.array_record"
    p.write_bytes(p.read_bytes()[:-10])
    with pytest.raises(ShardError, match=r"frames-00002\.array_record: corrupt \(size"):
        ShardReader(shard_dir, verify=False)          # the size check needs no hashing


def test_reader_corrupt_index_and_manifest(shard_dir):
    idx = shard_dir / "index.npz"
    data = bytearray(idx.read_bytes())
    data[len(data) // 2] ^= 0x01
    idx.write_bytes(bytes(data))
    with pytest.raises(ShardError, match=r"index\.npz: corrupt"):
        ShardReader(shard_dir)
    (shard_dir / "MANIFEST.json").write_text("{")
    with pytest.raises(ShardError, match="corrupt manifest"):
        ShardReader(shard_dir)


def _convert_with_bad_record(tmp_path, monkeypatch, bad: bytes, at: int = 5):
    """Shards whose frame ``at`` is ``bad`` instead of a JPEG; the manifest is written after
    the frames, so it verifies."""
    real, calls = shards.encode_jpeg, []

    def encode(frame, quality=90):
        calls.append(1)
        return bad if len(calls) == at + 1 else real(frame, quality)

    monkeypatch.setattr(shards, "encode_jpeg", encode)
    dst = tmp_path / "bad_record"
    convert([synthetic(5, "t0"), synthetic(6, "t1")], dst, frames_per_shard=4,
            encoding="jpeg")
    monkeypatch.setattr(shards, "encode_jpeg", real)
    return dst


def test_raw_records_are_exact_and_checked(tmp_path):
    t = synthetic(5, "raw")
    rng = np.random.default_rng(3)
    t = dataclasses.replace(t, frames=rng.integers(0, 255, t.frames.shape, dtype=np.uint8))
    dst = tmp_path / "raw"
    convert([t], dst)                                      # small frames: auto -> raw
    r = ShardReader(dst)
    assert r.manifest["encoding"] == "raw"
    np.testing.assert_array_equal(r.frame(0), t.frames[0])  # bit-exact, no JPEG loss
    # a raw record of the wrong length names shard and record
    r._raw, r.manifest["image_size"] = True, [r.manifest["image_size"][0] + 1,
                                              r.manifest["image_size"][1]]
    with pytest.raises(ShardError, match=r"frames-00000\.array_record: record 0 has"):
        r.frame(0)


def test_reader_record_not_a_jpeg(tmp_path, monkeypatch):
    dst = _convert_with_bad_record(tmp_path, monkeypatch, b"definitely not a JPEG")
    r = ShardReader(dst)                                   # manifest verifies
    for i in (0, 4, 6, r.num_frames - 1):
        np.testing.assert_allclose(r.frame(i).mean((0, 1)), RED, atol=6)
    # global frame 5 is record 1 of the second shard (4 frames per shard)
    with pytest.raises(ShardError, match=r"frames-00001\.array_record: record 1 is not a "
                                         r"decodable JPEG"):
        r.frame(5)
    with pytest.raises(IndexError):
        r.frame(r.num_frames)


def test_reader_empty_record(tmp_path, monkeypatch):
    dst = _convert_with_bad_record(tmp_path, monkeypatch, b"")
    with pytest.raises(ShardError, match=r"frames-00001\.array_record: record 1"):
        ShardReader(dst).frame(5)


def test_resample_epoch_timestamps_keep_last_frame():
    t = synthetic(9, "epoch")
    t = dataclasses.replace(t, timestamps=1.7e9 + np.arange(9) / 4.0)   # 2.0 s at 4 Hz
    assert len(resample(t)) == frames_at_5hz(9) == 11


# ------------------------------------------------- nothing lost on failure (issue 21)


def _files(d):
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def _bad(name):
    t = synthetic(5, name)
    return dataclasses.replace(t, timestamps=t.timestamps[::-1].copy())   # time runs back


def test_failed_conversion_into_an_unfinished_folder_keeps_its_frames(shard_dir, tmp_path):
    """The defect: converting into a folder without MANIFEST.json deleted its frames before
    anything was validated, also when the conversion then failed."""
    (shard_dir / "MANIFEST.json").unlink()
    before = _files(shard_dir)
    with pytest.raises(ConversionError, match="no trajectory found.*left as it was"):
        convert([], shard_dir)
    assert _files(shard_dir) == before
    with pytest.raises(ConversionError, match="no valid trajectory.*reasons in"):
        convert([_bad("b0"), ("b1", "unreadable")], shard_dir)
    after = _files(shard_dir)
    assert {k: v for k, v in after.items() if k != "rejects.jsonl"} == {
        k: v for k, v in before.items() if k != "rejects.jsonl"}
    assert len(read_rejects(shard_dir)) == 2
    assert not shards.staging_dir(shard_dir).exists()


def test_failed_overwrite_keeps_a_complete_folder_readable(shard_dir):
    before = _files(shard_dir)
    with pytest.raises(ConversionError, match=r"reasons in .*shards\.rejects\.jsonl"):
        convert([_bad("b0"), synthetic(5, "ok")], shard_dir, overwrite=True,
                max_reject_fraction=0.2)
    assert _files(shard_dir) == before                 # its rejects.jsonl too (checksummed)
    assert ShardReader(shard_dir).num_trajectories == 2
    rejects = (shard_dir.parent / "shards.rejects.jsonl").read_text().splitlines()
    assert [json.loads(r)["trajectory"] for r in rejects] == ["b0"]


def test_interrupted_conversion_leaves_the_old_folder_and_no_staging(shard_dir):
    before = _files(shard_dir)

    def source():
        yield synthetic(5, "new")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        convert(source(), shard_dir, overwrite=True)
    assert _files(shard_dir) == before
    assert not shards.staging_dir(shard_dir).exists()
    # a stale staging folder (a SIGKILLed conversion) is cleaned by the next writer
    shards.staging_dir(shard_dir).mkdir()
    (shards.staging_dir(shard_dir) / "frames-00000.array_record").write_bytes(b"junk")
    convert([synthetic(7, "t2")], shard_dir, overwrite=True)
    assert ShardReader(shard_dir).num_trajectories == 1
    assert not shards.staging_dir(shard_dir).exists()


def test_empty_source_leaves_no_output_folder(tmp_path):
    with pytest.raises(ConversionError, match="no trajectory found"):
        convert([], tmp_path / "new")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_utm_scale_positions_keep_their_waypoints(tmp_path):
    """Positions are stored in float64: at UTM-like coordinates (x + 5e5, y + 4e6 m) float32
    moved the converted waypoints by up to 0.87 spacing units."""
    from s2e_jax.data.anchors import normalised_waypoints

    rng = np.random.default_rng(0)
    n = 30
    pos = np.cumsum(rng.uniform(0.1, 0.3, (n, 2)), 0)
    yaw = np.arctan2(*np.gradient(pos, axis=0).T[::-1])
    make = lambda p: Trajectory(positions=p, yaw=yaw, timestamps=np.arange(n) * 0.2,
                                frames=np.stack([solid(RED)] * n), dataset="recon",
                                spacing=0.25, name="t")
    convert([make(pos)], tmp_path / "local")
    convert([make(pos + [5e5, 4e6])], tmp_path / "utm")
    idx = [ShardReader(tmp_path / d).index for d in ("local", "utm")]
    assert idx[1]["positions"].dtype == np.float64
    a, b = (normalised_waypoints(i, 10) for i in idx)
    np.testing.assert_allclose(b, a, atol=1e-6)


_FAULT_SCRIPT = r"""
import resource, signal, sys, time
import numpy as np
from s2e_jax.data.record import Trajectory
from s2e_jax.data.shards import convert

dst, mode = sys.argv[1], sys.argv[2]

def traj(i, n=40):
    frames = np.random.default_rng(i).integers(0, 255, (n, 32, 32, 3), dtype=np.uint8)
    return Trajectory(positions=np.stack([0.1 * np.arange(n), np.zeros(n)], -1),
                      yaw=np.zeros(n), timestamps=np.arange(n) * 0.2, frames=frames,
                      dataset="scand", spacing=0.38, name=f"t{i}")

def slow():
    for i in range(1000):
        print("wrote", i, flush=True)
        yield traj(i)
        time.sleep(0.05)

if mode == "full":       # a file-size limit stands in for a full disk
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, resource.RLIM_INFINITY))
    try:
        convert([traj(i) for i in range(1, 4)], dst, overwrite=True, encoding="raw")
    except Exception as e:
        print(type(e).__name__, e)
else:
    convert(slow(), dst, overwrite=True, frames_per_shard=8)
"""


def _fault(dst, mode, **kw):
    import os
    import pathlib
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root), JAX_PLATFORMS="cpu")
    return subprocess.Popen([sys.executable, "-c", _FAULT_SCRIPT, str(dst), mode], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_sigkill_during_conversion_leaves_the_old_folder_and_a_clean_rerun(shard_dir):
    import signal

    before = _files(shard_dir)
    p = _fault(shard_dir, "kill")
    for line in p.stdout:                       # staged frames exist: kill it mid-write
        if line.startswith("wrote 5"):
            break
    assert any(shards.staging_dir(shard_dir).glob("frames-*"))
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=60)
    assert _files(shard_dir) == before and ShardReader(shard_dir).num_trajectories == 2
    convert([synthetic(7, "again")], shard_dir, overwrite=True)     # the rerun starts clean
    assert ShardReader(shard_dir).num_trajectories == 1
    assert not shards.staging_dir(shard_dir).exists()


def test_full_disk_during_a_shard_write_is_one_clear_error(shard_dir):
    before = _files(shard_dir)
    out, err = _fault(shard_dir, "full").communicate(timeout=120)
    assert out.startswith("ShardError") and "write failed" in out and "disk full" in out, (
        out, err[-2000:])
    assert _files(shard_dir) == before and ShardReader(shard_dir).num_trajectories == 2
    assert not shards.staging_dir(shard_dir).exists()
