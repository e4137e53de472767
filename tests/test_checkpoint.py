"""Tests for s2e_jax.checkpoint: fresh-process round trips, crash safety, retention, export."""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from s2e_jax.checkpoint import (
    Checkpointer,
    CheckpointError,
    export_policy,
    load_policy,
    read_config,
)

REPO = pathlib.Path(__file__).resolve().parents[1]
TMP_GLOB = "*.orbax-checkpoint-tmp*"

# Imported by the subprocesses (written to tmp_path) and by the test itself.
HELPER = textwrap.dedent("""
    import json, os, signal, sys
    import jax, jax.numpy as jnp, numpy as np, optax
    from flax import struct
    from s2e_jax.checkpoint import Checkpointer

    CONFIG = {"env": {"name": "maze", "size": [8, 8]}, "lr": 0.001, "seed": 3}
    DATA_STATE = {"epoch": 2, "offset": 17, "files": ["a", "b"]}

    @struct.dataclass
    class TrainState:
        params: dict
        step: int
        rng: jax.Array
        opt_state: object

    def make_state():
        k1, k2, k3 = jax.random.split(jax.random.PRNGKey(0), 3)
        params = {"dense": {"kernel": jax.random.normal(k1, (8, 16), jnp.float32),
                            "bias": jax.random.normal(k2, (16,)).astype(jnp.bfloat16)},
                  "emb": jax.random.normal(k3, (4, 8)).astype(jnp.bfloat16)}
        tx = optax.adam(1e-3)
        opt_state = tx.init(params)
        grads = jax.tree.map(lambda p: jnp.ones_like(p) * 0.3, params)
        updates, opt_state = tx.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return TrainState(params=params, step=7, rng=jax.random.PRNGKey(42), opt_state=opt_state)

    def abstract_target():
        sds = lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype)  # no sharding: default device
        return jax.tree.map(sds, jax.eval_shape(make_state)).replace(step=0)

    def flat(tree):
        leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
        return {jax.tree_util.keystr(p): x for p, x in leaves}

    def main(mode, directory, out=None):
        if mode == "save":  # exits WITHOUT close(): the exit hook must finalise the save
            global KEEP_ALIVE
            KEEP_ALIVE = Checkpointer(directory)
            KEEP_ALIVE.save(7, make_state(), config=CONFIG, data_state=DATA_STATE)
        elif mode == "restore":
            r = Checkpointer(directory).restore(abstract_target())
            arrays = {k: np.asarray(v) for k, v in flat(r.state).items()}
            np.savez(out, **{k: a.reshape(-1).view(np.uint8) for k, a in arrays.items()})
            meta = {"dtypes": {k: a.dtype.name for k, a in arrays.items()},
                    "shapes": {k: list(a.shape) for k, a in arrays.items()},
                    "step": r.step, "config": r.config, "data_state": r.data_state,
                    "state_type": type(r.state).__name__, "step_type": type(r.state.step).__name__}
            with open(out + ".json", "w") as f:
                json.dump(meta, f)
        elif mode == "kill":
            ck = Checkpointer(directory)
            ck.save(1, {"w": jnp.arange(10, dtype=jnp.float32)}, config={"step": 1})
            ck.wait()
            big = jnp.arange(50_000_000, dtype=jnp.float32)  # 200 MB
            ck.save(2, {"w": jnp.zeros(10), "big": big}, config={"step": 2})
            tmp = [p for p in os.listdir(directory) if ".orbax-checkpoint-tmp" in p]
            print("TMP_SEEN" if tmp else "NO_TMP", tmp, flush=True)
            os.kill(os.getpid(), signal.SIGKILL)

    if __name__ == "__main__":
        main(*sys.argv[1:])
""")


@pytest.fixture
def helper(tmp_path, monkeypatch):
    path = tmp_path / "ckpt_helper.py"
    path.write_text(HELPER)
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    sys.modules.pop("ckpt_helper", None)
    mod = importlib.import_module("ckpt_helper")
    yield path, mod
    sys.modules.pop("ckpt_helper", None)


def run_helper(path, *args, check=True):
    env = dict(
        os.environ,
        JAX_PLATFORMS="cpu",
        PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    )
    proc = subprocess.run(
        [sys.executable, str(path), *map(str, args)],
        env=env,
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    if check:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def assert_bitwise(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape
    assert np.array_equal(a.reshape(-1).view(np.uint8), b.reshape(-1).view(np.uint8))


def test_fresh_process_roundtrip_is_bitwise(helper, tmp_path):
    path, mod = helper
    ckdir, out = tmp_path / "ck", str(tmp_path / "restored.npz")
    run_helper(path, "save", ckdir)
    assert not list(ckdir.glob(TMP_GLOB)) and (ckdir / "7").is_dir()
    run_helper(path, "restore", ckdir, out)
    meta = json.loads(pathlib.Path(out + ".json").read_text())
    assert meta["step"] == 7 and meta["state_type"] == "TrainState" and meta["step_type"] == "int"
    assert meta["config"] == mod.CONFIG and meta["data_state"] == mod.DATA_STATE
    expected = {k: np.asarray(v) for k, v in mod.flat(mod.make_state()).items()}
    got = np.load(out)
    assert set(got.files) == set(expected)
    assert {"bfloat16", "float32", "uint32", "int32", "int64"} <= set(meta["dtypes"].values())
    for k, e in expected.items():
        a = (
            got[k]
            .view(np.dtype(meta["dtypes"][k]) if meta["dtypes"][k] != "bfloat16" else jnp.bfloat16)
            .reshape(meta["shapes"][k])
        )
        assert_bitwise(a, e)
    assert read_config(ckdir) == mod.CONFIG


def test_killed_save_leaves_last_finalised_step(helper, tmp_path):
    path, _ = helper
    ckdir = tmp_path / "ck"
    proc = run_helper(path, "kill", ckdir, check=False)
    assert proc.returncode == -9, proc.stderr[-3000:]
    assert "TMP_SEEN" in proc.stdout, proc.stdout
    assert list(ckdir.glob(TMP_GLOB)), "the killed save should leave a temp folder behind"
    with Checkpointer(ckdir) as ck:
        assert not list(ckdir.glob(TMP_GLOB))
        assert ck.latest_step() == 1 and ck.all_steps() == [1]
        r = ck.restore({"w": jax.ShapeDtypeStruct((10,), jnp.float32)})
    assert r.step == 1 and r.config == {"step": 1} and r.data_state is None
    assert_bitwise(r.state["w"], np.arange(10, dtype=np.float32))


def test_mismatch_names_every_key_and_restores_nothing(tmp_path, monkeypatch):
    state = {
        "a": jnp.ones((3, 4)),
        "b": {"c": jnp.arange(5, dtype=jnp.int32)},
        "gone": jnp.zeros(2),
    }
    with Checkpointer(tmp_path / "ck", async_save=False) as ck:
        ck.save(1, state, config={})
        target = {
            "a": jnp.ones((3, 5)),
            "b": {"c": jnp.zeros(5, jnp.float32)},
            "new": jax.ShapeDtypeStruct((2,), jnp.float32),
        }

        def no_restore(*a, **k):
            raise AssertionError("orbax restore must not run on a mismatched target")

        monkeypatch.setattr(ck._mngr, "restore", no_restore)
        with pytest.raises(CheckpointError) as err:
            ck.restore(target)
        msg = str(err.value)
        assert "a: saved (3, 4) float32, expected (3, 5) float32" in msg
        assert "b/c: saved (5,) int32, expected (5,) float32" in msg
        assert "missing" in msg and "new" in msg and "extra" in msg and "gone" in msg
        assert str(tmp_path / "ck") in msg
        with pytest.raises(CheckpointError, match=r"step 5 not found.*available steps: \[1\]"):
            ck.restore(state, step=5)


def test_retention_keep_last_and_every(tmp_path):
    # orbax keep_period -> EveryNSteps(exact_interval=True): keeps step % keep_every == 0,
    # unioned with LatestN(max_to_keep): last two {6, 7} | multiples of 3 {3, 6} = {3, 6, 7}.
    ckdir = tmp_path / "ck"
    with Checkpointer(ckdir, max_to_keep=2, keep_every=3, async_save=False) as ck:
        for step in range(1, 8):
            ck.save(step, {"x": jnp.full((2,), step)}, config={"step": step})
        assert ck.all_steps() == [3, 6, 7]
    assert sorted(int(p.name) for p in ckdir.iterdir() if p.name.isdigit()) == [3, 6, 7]
    with Checkpointer(ckdir) as ck:
        assert ck.all_steps() == [3, 6, 7] and ck.latest_step() == 7
        assert read_config(ckdir, 3) == {"step": 3}
        with pytest.raises(CheckpointError, match="steps must increase"):
            ck.save(5, {"x": jnp.zeros(2)}, config={})


def test_typed_keys_and_concrete_targets(tmp_path):
    state = {"key": jax.random.key(3), "w": jnp.arange(4.0)}
    with Checkpointer(tmp_path / "ck") as ck:
        ck.save(1, state, config={"a": 1}, data_state={"i": 5})
        r = ck.restore({"key": jax.random.key(0), "w": jnp.zeros(4)})
        assert jax.dtypes.issubdtype(r.state["key"].dtype, jax.dtypes.prng_key)
        assert_bitwise(jax.random.key_data(r.state["key"]), jax.random.key_data(state["key"]))
        assert r.data_state == {"i": 5}
        raw = ck.restore(
            {"key": jax.ShapeDtypeStruct((2,), jnp.uint32), "w": np.zeros(4, np.float32)}
        )
        assert_bitwise(raw.state["key"], jax.random.key_data(state["key"]))
        assert isinstance(raw.state["w"], jax.Array)
    ck.close()  # idempotent


def test_export_and_load_policy(tmp_path):
    params = {
        "enc": {
            "kernel": jax.random.normal(jax.random.PRNGKey(1), (5, 3)),
            "bias": jnp.arange(3).astype(jnp.bfloat16),
        },
        "head": {"kernel": np.arange(6, dtype=np.int32).reshape(3, 2)},
    }
    model_config = {"hidden": [64, 64], "activation": "tanh"}
    path = export_policy(tmp_path / "out" / "policy.msgpack", params, model_config)
    assert path.is_file() and [p.name for p in path.parent.iterdir()] == ["policy.msgpack"]
    loaded, cfg = load_policy(path)
    assert cfg == model_config
    for got, want in zip(jax.tree.leaves(loaded), jax.tree.leaves(params), strict=True):
        assert_bitwise(got, want)
    restored, _ = load_policy(path.parent, target=params)  # a directory finds policy.msgpack
    assert jax.tree.structure(restored) == jax.tree.structure(params)

    bad = jax.tree.map(lambda x: x, params)
    bad["enc"]["kernel"] = jnp.zeros((5, 4))
    with pytest.raises(
        CheckpointError, match=r"enc/kernel: saved \(5, 3\) float32, expected \(5, 4\)"
    ):
        load_policy(path, target=bad)

    corrupt = tmp_path / "corrupt.msgpack"
    corrupt.write_bytes(b"\xc1\x00not msgpack at all")
    with pytest.raises(CheckpointError, match="corrupt.msgpack"):
        load_policy(corrupt)
    other = tmp_path / "other.msgpack"
    other.write_bytes(__import__("flax").serialization.msgpack_serialize({"format": "x"}))
    with pytest.raises(CheckpointError, match="other.msgpack.*not an 's2e-policy' file"):
        load_policy(other)
    with pytest.raises(CheckpointError, match="missing.msgpack"):
        load_policy(tmp_path / "missing.msgpack")


def test_policy_checksum_refuses_a_flipped_bit(tmp_path):
    """A flipped bit in a parameter's bytes loaded without error before (one value became
    2e35); the header's sha256 of the payload now refuses it, naming the file."""
    import flax.serialization as fs

    params = {"w": np.full((64,), 0.5, np.float32)}
    path = export_policy(tmp_path / "p.msgpack", params, {"m": 1})
    raw = bytearray(path.read_bytes())
    at = raw.find(np.float32(0.5).tobytes() * 4) + 2       # inside the parameter's bytes
    raw[at] ^= 0x40
    flipped = tmp_path / "flipped.msgpack"
    flipped.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="flipped.msgpack is corrupt: the sha256"):
        load_policy(flipped)
    # a flip in the header's model config is caught too
    raw = bytearray(path.read_bytes())
    raw[raw.find(b'{"m": 1}') + 6] = ord("2")
    flipped.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_policy(flipped)
    # version-1 files (no checksum) still load
    v1 = tmp_path / "v1.msgpack"
    v1.write_bytes(fs.msgpack_serialize({"format": "s2e-policy", "version": 1,
                                         "model_config": '{"m": 1}', "params": params}))
    loaded, cfg = load_policy(v1)
    assert cfg == {"m": 1}
    np.testing.assert_array_equal(loaded["w"], params["w"])


def test_restore_without_checkpoint(tmp_path):
    with Checkpointer(tmp_path / "empty") as ck:
        assert ck.latest_step() is None and ck.all_steps() == []
        with pytest.raises(CheckpointError, match=f"no checkpoint found in {tmp_path / 'empty'}"):
            ck.restore({"x": jnp.zeros(2)})
    with pytest.raises(CheckpointError, match="does not exist"):
        read_config(tmp_path / "nowhere")


def test_zero_size_leaves_round_trip(tmp_path):
    """orbax cannot store zero-size arrays; they are rebuilt from the target on restore."""
    import jax.numpy as jnp

    from s2e_jax.checkpoint import Checkpointer

    state = {"w": jnp.arange(3.0), "act": jnp.zeros((0,)), "nested": {"e": jnp.zeros((2, 0))}}
    with Checkpointer(tmp_path / "z", async_save=False) as ck:
        ck.save(1, state, config={"a": 1})
        r = ck.restore(jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), state))
    assert r.state["act"].shape == (0,) and r.state["nested"]["e"].shape == (2, 0)
    np.testing.assert_array_equal(np.asarray(r.state["w"]), np.arange(3.0))
    # placed on a mesh, every leaf comes back with the target's sharding and type, so a
    # resumed job lowers the program it compiled before (and hits the compilation cache)
    mesh = jax.sharding.Mesh(np.array(jax.devices()[:1]), ("data",))
    placed = jax.device_put(state, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))
    with Checkpointer(tmp_path / "z", async_save=False) as ck:
        r = ck.restore(placed)
    aval = lambda x: (x.shape, x.dtype, x.weak_type, x.sharding)
    assert jax.tree.map(aval, r.state) == jax.tree.map(aval, placed)


_FULL_DISK = r"""
import resource, signal, sys
import jax.numpy as jnp, numpy as np
from s2e_jax.checkpoint import Checkpointer, CheckpointError

d = sys.argv[1]
w = lambda seed: jnp.asarray(np.random.default_rng(seed).normal(size=200_000), jnp.float32)
with Checkpointer(d, async_save=False) as ck:
    ck.save(1, {"w": w(0)}, config={"s": 1})
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # a file-size limit stands in for a full disk
resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, resource.RLIM_INFINITY))
try:
    with Checkpointer(d) as ck:
        ck.save(2, {"w": w(1)}, config={"s": 2})
except CheckpointError as e:
    print("REFUSED", e)
"""


def test_full_disk_during_a_checkpoint_save(tmp_path):
    """The failed save is one CheckpointError naming the folder; no half-written step loads:
    the next Checkpointer sees step 1 only and restores it bitwise."""
    import os
    import pathlib
    import subprocess
    import sys

    root = pathlib.Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root), JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", _FULL_DISK, str(tmp_path / "ck")], env=env,
                       capture_output=True, text=True, timeout=300)
    assert f"REFUSED saving a checkpoint in {tmp_path / 'ck'} failed" in r.stdout, (
        r.stdout, r.stderr[-2000:])
    assert "is the disk full?" in r.stdout
    with Checkpointer(tmp_path / "ck") as ck:
        assert ck.all_steps() == [1]
        got = ck.restore({"w": jax.ShapeDtypeStruct((200_000,), jnp.float32)})
    assert got.step == 1
    want = np.random.default_rng(0).normal(size=200_000).astype(np.float32)
    assert_bitwise(got.state["w"], want)


def test_restore_saved_reads_a_step_without_a_target(tmp_path):
    """``restore_saved`` gives the saved tree as host arrays: a dataclass as a dict of its
    fields, a PRNG key as its uint32 data, a zero-size leaf as None, values bitwise."""
    from flax import struct

    @struct.dataclass
    class State:
        params: dict
        rng: jax.Array

    state = {"train": State({"w": jnp.arange(6.0).reshape(2, 3), "b": jnp.ones(2, jnp.bfloat16)},
                            jax.random.key(3)),
             "env": {"x": jnp.arange(4), "none": jnp.zeros((0, 2))}}
    with Checkpointer(tmp_path, async_save=False) as ck:
        ck.save(7, state, config={"a": 1})
    with Checkpointer(tmp_path, async_save=False) as ck:
        r = ck.restore_saved()
    assert r.step == 7 and r.config == {"a": 1}
    np.testing.assert_array_equal(r.state["train"]["params"]["w"], np.arange(6.0).reshape(2, 3))
    assert r.state["train"]["params"]["b"].dtype == jnp.bfloat16
    np.testing.assert_array_equal(r.state["train"]["rng"],
                                  np.asarray(jax.random.key_data(jax.random.key(3))))
    assert r.state["env"]["none"] is None
    assert isinstance(r.state["env"]["x"], np.ndarray)
