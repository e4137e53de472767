"""Tests for s2e_jax.run: run folders, metrics.jsonl, TensorBoard events, progress bars."""

import dataclasses
import datetime
import io
import json
import math
import os
import struct
import types

import jax.numpy as jnp
import numpy as np
import pytest

from envs.config import CameraConfig, EnvConfig
from s2e_jax import config as C
from s2e_jax import run as run_lib
from s2e_jax.run import Run, progress, quiet, read_metrics

CFG = EnvConfig(task="pedestrian", camera=CameraConfig(height=32, depth=False))


def read_events(path):
    """Scalars ``{tag: [(step, value), ...]}`` from a TFRecord event file (no CRC check)."""
    from tensorboardX.proto import event_pb2

    data = path.read_bytes()
    out, i, n_events = {}, 0, 0
    while i < len(data):
        (length,) = struct.unpack("<Q", data[i:i + 8])
        payload = data[i + 12:i + 12 + length]
        assert len(payload) == length, "truncated event record"
        i += 12 + length + 4
        ev = event_pb2.Event.FromString(payload)
        n_events += 1
        for v in ev.summary.value:
            value = v.simple_value if v.HasField("simple_value") else v.tensor.float_val[0]
            out.setdefault(v.tag, []).append((ev.step, value))
    assert i == len(data)
    return out, n_events


def test_run_folder_config_metrics_tensorboard(tmp_run_root):
    run = Run(tmp_run_root, "exp", CFG)
    assert run.dir.parent == tmp_run_root
    assert run.dir.name.startswith("exp-")
    stamp = run.dir.name[len("exp-"):]
    datetime.datetime.strptime(stamp, "%Y%m%d-%H%M%S")  # the folder is <name>-<timestamp>
    assert C.load_json(EnvConfig, run.dir / "config.json") == CFG
    assert json.loads((run.dir / "config.json").read_text())["camera"]["height"] == 32

    got0 = run.log(0, {
        "py_float": 1.5,
        "py_int": 3,
        "np_f32": np.float32(0.25),
        "np_0d": np.array(2.0),
        "np_i64": np.int64(7),
        "jax_0d": jnp.asarray(4.5),
        "jax_i32": jnp.asarray(9, dtype=jnp.int32),
        "flag": True,
        "vector": np.arange(3.0),          # non-scalar: skipped
        "jax_vector": jnp.ones((2, 2)),    # non-scalar: skipped
        "text": "hello",                   # non-numeric: skipped
        "none": None,                      # skipped
        "nested": {"a": 1.0},              # skipped
        "empty": np.zeros((0,)),           # skipped
    })
    assert got0 == {"py_float": 1.5, "py_int": 3.0, "np_f32": 0.25, "np_0d": 2.0,
                    "np_i64": 7.0, "jax_0d": 4.5, "jax_i32": 9.0, "flag": 1.0}
    assert all(type(v) is float for v in got0.values())
    got1 = run.log(np.int64(10), {"loss": float("nan"), "ret": np.float32(np.inf),
                                  "neg": -np.inf, "py_float": 2.5})
    assert math.isnan(got1["loss"]) and got1["ret"] == math.inf
    run.log(20, {})
    run.close()
    run.close()  # idempotent

    rows = read_metrics(run.dir)
    assert rows == [
        {"step": 0, "py_float": 1.5, "py_int": 3.0, "np_f32": 0.25, "np_0d": 2.0,
         "np_i64": 7.0, "jax_0d": 4.5, "jax_i32": 9.0, "flag": 1.0},
        {"step": 10, "loss": "nan", "ret": "inf", "neg": "-inf", "py_float": 2.5},
        {"step": 20},
    ]
    # Every line is strict JSON (no bare NaN / Infinity tokens).
    for line in (run.dir / "metrics.jsonl").read_text().splitlines():
        json.loads(line, parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))

    events = sorted((run.dir / "tb").glob("events.out.tfevents.*"))
    assert len(events) == 1 and events[0].stat().st_size > 0
    scalars, n_events = read_events(events[0])
    assert n_events >= 1 + 8 + 4
    assert scalars["py_float"] == [(0, 1.5), (10, 2.5)]
    assert scalars["jax_0d"] == [(0, 4.5)]
    assert scalars["np_f32"] == [(0, 0.25)]
    assert scalars["jax_i32"] == [(0, 9.0)]
    assert math.isnan(scalars["loss"][0][1]) and scalars["loss"][0][0] == 10
    assert "vector" not in scalars and "text" not in scalars and "jax_vector" not in scalars


def test_same_name_same_second_distinct(tmp_run_root, monkeypatch):
    fixed = datetime.datetime(2024, 5, 6, 7, 8, 9)
    fake_dt = types.SimpleNamespace(
        datetime=types.SimpleNamespace(now=lambda *a, **k: fixed))
    monkeypatch.setattr(run_lib, "_dt", fake_dt)
    runs = [Run(tmp_run_root, "same", CFG, tensorboard=False) for _ in range(3)]
    for r in runs:
        r.close()
    names = [r.dir.name for r in runs]
    assert names == ["same-20240506-070809", "same-20240506-070809-1",
                     "same-20240506-070809-2"]
    assert len({r.dir for r in runs}) == 3
    for r in runs:
        assert C.load_json(EnvConfig, r.dir / "config.json") == CFG
        assert not (r.dir / "tb").exists()
    other = Run(tmp_run_root, "other", CFG, tensorboard=False)
    other.close()
    assert other.dir.name == "other-20240506-070809"


def test_same_name_real_clock(tmp_run_root):
    a = Run(tmp_run_root, "x", CFG, tensorboard=False)
    b = Run(tmp_run_root, "x", CFG, tensorboard=False)
    a.close()
    b.close()
    assert a.dir != b.dir and a.dir.exists() and b.dir.exists()


def test_explicit_directory_and_paths(tmp_path):
    d = tmp_path / "fixed" / "run"
    with Run(None, "ignored", CFG, directory=d, tensorboard=False) as run:
        assert run.dir == d
        assert run.checkpoint_dir == d / "checkpoints"
        p = run.path("videos", "a", "clip.mp4")
        assert p == d / "videos" / "a" / "clip.mp4"
        assert p.parent.is_dir() and not p.exists()
        run.log(1, {"x": 1.0})
    assert run._jsonl.closed
    assert read_metrics(d) == [{"step": 1, "x": 1.0}]
    # Reopening the same directory appends to metrics.jsonl.
    with Run(None, "ignored", CFG, directory=d, tensorboard=False) as run:
        run.log(2, {"x": 2.0})
    assert read_metrics(d) == [{"step": 1, "x": 1.0}, {"step": 2, "x": 2.0}]


def test_metrics_visible_before_close(tmp_run_root):
    run = Run(tmp_run_root, "live", CFG, tensorboard=False)
    try:
        run.log(5, {"a": 1.0})
        assert read_metrics(run.dir) == [{"step": 5, "a": 1.0}]  # line buffered
    finally:
        run.close()


# --------------------------------------------------------------------------- progress / quiet
@pytest.mark.parametrize("env,expected_quiet", [
    ({"S2E_QUIET": "1"}, True),
    ({"S2E_QUIET": "yes"}, True),
    ({"CI": "true"}, True),
    ({"CI": "1", "S2E_QUIET": "0"}, True),
    ({}, False),
    ({"S2E_QUIET": "0"}, False),
    ({"S2E_QUIET": ""}, False),
    ({"CI": ""}, False),
])
def test_progress_quiet(monkeypatch, env, expected_quiet):
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("S2E_QUIET", raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert quiet() is expected_quiet
    buf = io.StringIO()
    bar = progress(range(4), desc="work", file=buf)
    try:
        assert bar.disable is expected_quiet
        assert list(bar) == [0, 1, 2, 3]
    finally:
        bar.close()
    if expected_quiet:
        assert buf.getvalue() == ""
    else:
        assert "work" in buf.getvalue()


def test_progress_total_manual_update(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.setenv("S2E_QUIET", "0")
    buf = io.StringIO()
    with progress(total=10, desc="manual", file=buf) as bar:
        bar.update(4)
        assert bar.n == 4 and bar.total == 10 and not bar.disable
    assert "manual" in buf.getvalue()


def test_stop_signal_records_the_first_signal_and_restores_handlers():
    import os
    import signal

    from s2e_jax.run import StopSignal

    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with StopSignal() as stop:
        assert stop.requested == ""
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.requested == "SIGINT"
        # after the first signal the previous handlers are back (a second one acts as usual)
        assert signal.getsignal(signal.SIGINT) == before[1]
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_a_second_writer_of_a_run_folder_is_refused(tmp_path):
    from s2e_jax.run import RunInUseError

    d = tmp_path / "run"
    with Run(None, "x", CFG, directory=d, tensorboard=False):
        with pytest.raises(RunInUseError, match=f"{d} is in use by pid {os.getpid()}"):
            Run(None, "x", CFG, directory=d, tensorboard=False)
    with Run(None, "x", CFG, directory=d, tensorboard=False) as run:   # free again
        run.log(1, {"x": 1.0})


def test_a_resumed_run_keeps_its_config_until_confirmed(tmp_path):
    d = tmp_path / "run"
    with Run(None, "x", CFG, directory=d, tensorboard=False):
        pass
    saved = (d / "config.json").read_text()
    changed = dataclasses.replace(CFG, horizon=CFG.horizon + 1)
    with Run(None, "x", changed, directory=d, tensorboard=False) as run:
        assert (d / "config.json").read_text() == saved      # e.g. the checkpoint refuses
        run.confirm()
        assert json.loads((d / "config.json").read_text())["horizon"] == CFG.horizon + 1
