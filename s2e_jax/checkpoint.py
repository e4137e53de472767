"""Run checkpoints (orbax) and single-file policy export (msgpack).

A step directory holds three items: ``state`` (the train-state pytree), ``config`` (the resolved
run config, JSON) and, when given, ``data_state`` (the data-iterator state, JSON). Saves are
asynchronous; only finalised steps are visible, and temp folders left by a killed process are
removed when a :class:`Checkpointer` opens the directory.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import hashlib
import json
import os
import pathlib
import shutil
import threading
import weakref
from typing import Any

import flax.serialization
import jax
import numpy as np
import orbax.checkpoint as ocp

POLICY_FORMAT, POLICY_VERSION, POLICY_FILENAME = "s2e-policy", 2, "policy.msgpack"
# version 1: params inline, no checksum (still read); version 2: params as one msgpack payload
# with the sha256 of the payload and the model config in the header, checked on load
_TMP_GLOB = "*.orbax-checkpoint-tmp*"


class CheckpointError(Exception):
    """A checkpoint or policy file is missing, malformed, or does not match the target."""


@dataclasses.dataclass(frozen=True)
class Restored:
    """What :meth:`Checkpointer.restore` returns."""

    step: int
    state: Any
    config: dict
    data_state: dict | None


# ----------------------------------------------------------------------------- tree helpers
def _path_str(path) -> str:
    parts = []
    for k in path:
        for attr in ("key", "name", "idx"):
            if hasattr(k, attr):
                parts.append(str(getattr(k, attr)))
                break
        else:
            parts.append(str(k))
    return "/".join(parts) or "<root>"


def _is_key(x) -> bool:
    dtype = getattr(x, "dtype", None)
    return dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key)


def _is_empty(x) -> bool:
    shape = getattr(x, "shape", None)
    return shape is not None and 0 in tuple(shape)


def _strip_empty(tree):
    """``tree`` with zero-size array leaves replaced by None (an empty subtree)."""
    return jax.tree.map(lambda x: None if _is_empty(x) else x, tree)


def _is_scalar(x) -> bool:
    return isinstance(x, (bool, int, float, np.generic))


def _key_to_data(tree):
    """Typed PRNG keys -> their uint32 key data (what goes to disk)."""
    return jax.tree.map(lambda x: jax.random.key_data(x) if _is_key(x) else x, tree)


def _abstract(x, default_sharding):
    """A leaf of the target -> ShapeDtypeStruct (with sharding) that orbax restores into."""
    if _is_scalar(x):
        return x
    sharding = getattr(x, "sharding", None) or default_sharding
    if _is_key(x):
        data = jax.eval_shape(jax.random.key_data, jax.ShapeDtypeStruct(x.shape, x.dtype))
        return jax.ShapeDtypeStruct(data.shape, data.dtype, sharding=sharding)
    return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding)


def _describe(shape, dtype) -> str:
    return f"{tuple(shape)} {np.dtype(dtype).name}"


def _compare(saved: dict, expected: dict, what: str) -> None:
    """Both map key path -> (shape, dtype, is_python_scalar); raise listing every mismatch."""
    problems = [
        f"  missing in {what}: {k} (expected {_describe(*expected[k][:2])})"
        for k in sorted(expected.keys() - saved.keys())
    ]
    problems += [
        f"  extra in {what}: {k} (saved {_describe(*saved[k][:2])})"
        for k in sorted(saved.keys() - expected.keys())
    ]
    for k in sorted(saved.keys() & expected.keys()):
        (s_shape, s_dtype, s_py), (e_shape, e_dtype, e_py) = saved[k], expected[k]
        s_dtype, e_dtype = np.dtype(s_dtype), np.dtype(e_dtype)
        # Python scalars are cast by orbax; only require the same kind (int/float/bool).
        same_dtype = s_dtype.kind == e_dtype.kind if (s_py or e_py) else s_dtype == e_dtype
        if tuple(s_shape) != tuple(e_shape) or not same_dtype:
            problems.append(
                f"  {k}: saved {_describe(s_shape, s_dtype)}, "
                f"expected {_describe(e_shape, e_dtype)}"
            )
    if problems:
        raise CheckpointError(f"{what} does not match the target:\n" + "\n".join(problems))


def _leaf_info(x) -> tuple:
    if _is_scalar(x):
        return (), np.asarray(x).dtype, True
    return tuple(x.shape), np.dtype(x.dtype), False


# ----------------------------------------------------------------------------- checkpointer
def _handlers() -> dict:
    return {
        "state": ocp.StandardCheckpointHandler(),
        "config": ocp.JsonCheckpointHandler(),
        "data_state": ocp.JsonCheckpointHandler(),
    }


_FINALIZERS: set = set()  # one weakref.finalize per open Checkpointer, run at interpreter exit
_HOOKED = False


def _close_manager(mngr) -> None:
    try:
        mngr.wait_until_finished()
    finally:
        mngr.close()


def _close_all() -> None:
    for fin in list(_FINALIZERS):
        fin()


def _register_exit_hook() -> None:
    """Finish pending saves at exit (registered once, on first use, not at import).

    A plain ``atexit`` hook runs too late: by then ``concurrent.futures`` has refused new work
    and orbax's finalisation (``asyncio.to_thread``) fails, leaving a tmp folder. Hooks from
    ``threading._register_atexit`` run first (LIFO, before non-daemon threads are joined).
    """
    global _HOOKED
    if not _HOOKED:
        try:
            threading._register_atexit(_close_all)
        except (AttributeError, RuntimeError):
            atexit.register(_close_all)
        _HOOKED = True


class Checkpointer:
    """Saves/restores train state + config + data state per step in ``directory``.

    Keeps the last ``max_to_keep`` steps plus every step that is a multiple of ``keep_every``.
    """

    def __init__(
        self,
        directory,
        *,
        max_to_keep: int = 3,
        keep_every: int | None = None,
        async_save: bool = True,
    ):
        self.directory = pathlib.Path(directory).absolute()
        self.directory.mkdir(parents=True, exist_ok=True)
        for tmp in self.directory.glob(_TMP_GLOB):  # unfinished saves of a killed process
            shutil.rmtree(tmp, ignore_errors=True)
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep,
            keep_period=keep_every,
            cleanup_tmp_directories=True,
            enable_async_checkpointing=async_save,
            create=True,
        )
        self._mngr = ocp.CheckpointManager(
            self.directory, item_handlers=_handlers(), options=options
        )
        self._closed = False
        # Waits + closes the manager when this object is closed, collected, or at exit; it
        # holds the manager, not `self`, so it never keeps a Checkpointer alive.
        self._finalizer = weakref.finalize(self, _close_manager, self._mngr)
        self._finalizer.atexit = False  # _close_all runs earlier than atexit would
        _FINALIZERS.difference_update([f for f in _FINALIZERS if not f.alive])
        _FINALIZERS.add(self._finalizer)
        _register_exit_hook()

    def save(self, step: int, state, *, config: dict, data_state: dict | None = None) -> None:
        # orbax refuses zero-size arrays (e.g. an MJX model without actuator activations):
        # they are left out and rebuilt from the target's shape on restore
        """Start saving ``step`` (asynchronously if enabled); returns once arrays are copied."""
        if self._closed:
            raise CheckpointError(f"Checkpointer for {self.directory} is closed")
        if not isinstance(config, dict) or not (data_state is None or isinstance(data_state, dict)):
            raise CheckpointError("config and data_state must be JSON dicts")
        items = {
            "state": ocp.args.StandardSave(_key_to_data(_strip_empty(state))),
            "config": ocp.args.JsonSave(config),
        }
        if data_state is not None:
            items["data_state"] = ocp.args.JsonSave(data_state)
        with self._save_errors():
            saved = self._mngr.save(int(step), args=ocp.args.Composite(**items))
        if not saved:
            raise CheckpointError(
                f"step {step} was not saved in {self.directory} "
                f"(latest step is {self.latest_step()}; steps must increase)"
            )

    def _check_step(self, step: int | None) -> int:
        if self._closed:
            raise CheckpointError(f"Checkpointer for {self.directory} is closed")
        self.wait()
        steps = self.all_steps()
        if not steps:
            raise CheckpointError(f"no checkpoint found in {self.directory}")
        if step is None:
            return steps[-1]
        if step not in steps:
            raise CheckpointError(
                f"step {step} not found in {self.directory}; available steps: {steps}"
            )
        return step

    def _state_metadata(self, step: int):
        """The saved state's tree of orbax leaf metadata (shape, dtype) at ``step``."""
        try:
            meta = self._mngr.item_metadata(step)["state"]
        except Exception as e:  # orbax raises many types
            raise CheckpointError(
                f"cannot read state metadata of step {step} in {self.directory}: {e}"
            ) from e
        return getattr(meta, "tree", meta)

    def restore(self, target, step: int | None = None) -> Restored:
        """Restore ``step`` (default: latest) into the shapes/dtypes/shardings of ``target``."""
        step = self._check_step(step)
        default_sharding = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        abstract = jax.tree.map(lambda x: _abstract(x, default_sharding), _strip_empty(target))
        meta_tree = self._state_metadata(step)
        saved = {
            _path_str(p): (m.shape, m.dtype, isinstance(m, ocp.metadata.ScalarMetadata))
            for p, m in jax.tree_util.tree_flatten_with_path(meta_tree)[0]
        }
        expected = {
            _path_str(p): _leaf_info(x)
            for p, x in jax.tree_util.tree_flatten_with_path(abstract)[0]
        }
        _compare(saved, expected, f"checkpoint {self.directory}/{step}")
        items = {"state": ocp.args.StandardRestore(abstract), "config": ocp.args.JsonRestore()}
        has_data = (self.directory / str(step) / "data_state").exists()
        if has_data:
            items["data_state"] = ocp.args.JsonRestore()
        out = self._mngr.restore(step, args=ocp.args.Composite(**items))
        it = iter(jax.tree.leaves(out["state"]))
        t_leaves, treedef = jax.tree.flatten(target)
        leaves = []
        for t in t_leaves:
            if _is_empty(t):     # not saved; placed as the target's (same program on resume)
                z = jax.numpy.zeros(t.shape, t.dtype)
                sharding = getattr(t, "sharding", None)
                leaves.append(z if sharding is None else jax.device_put(z, sharding))
                continue
            v = next(it)
            leaves.append(jax.random.wrap_key_data(v, impl=t.dtype._impl) if _is_key(t) else v)
        return Restored(
            step=step,
            state=jax.tree.unflatten(treedef, leaves),
            config=dict(out["config"]),
            data_state=dict(out["data_state"]) if has_data else None,
        )

    def restore_saved(self, step: int | None = None) -> Restored:
        """Restore ``step`` (default: latest) in the structure, shapes and dtypes it was saved
        with, as host arrays in nested dicts / lists (a dataclass comes back as a dict of its
        fields, a PRNG key as its uint32 data, a zero-size leaf as None): reading a run
        without the job code that wrote it."""
        step = self._check_step(step)
        sharding = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        abstract = jax.tree.map(
            lambda m: jax.ShapeDtypeStruct(tuple(m.shape), m.dtype, sharding=sharding),
            self._state_metadata(step))
        out = self._mngr.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract), config=ocp.args.JsonRestore()))
        return Restored(step=step, state=jax.device_get(out["state"]),
                        config=dict(out["config"]), data_state=None)

    def latest_step(self) -> int | None:
        """The newest step (finalised, unless a save of this instance is still in flight)."""
        return self._mngr.latest_step()

    def all_steps(self) -> list[int]:
        """All kept steps, ascending."""
        return sorted(self._mngr.all_steps())

    @contextlib.contextmanager
    def _save_errors(self):
        """A failed write (a full disk, a quota) as one CheckpointError naming the folder; the
        unfinished step stays a temporary folder that the next Checkpointer removes."""
        try:
            yield
        except CheckpointError:
            raise
        except Exception as e:  # noqa: BLE001 - orbax / tensorstore raise many types
            first = str(e).splitlines()[0][:300] if str(e) else type(e).__name__
            raise CheckpointError(f"saving a checkpoint in {self.directory} failed ({first}); "
                                  f"is the disk full? The last finalised step restores on "
                                  f"resume") from None

    def wait(self) -> None:
        """Block until pending async saves are finalised."""
        if not self._closed:
            with self._save_errors():
                self._mngr.wait_until_finished()

    def close(self) -> None:
        """Wait for pending saves and close the manager (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            with self._save_errors():
                self._finalizer()
        finally:
            _FINALIZERS.discard(self._finalizer)

    def __enter__(self) -> Checkpointer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_config(directory, step: int | None = None) -> dict:
    """The JSON config saved with ``step`` (default: latest) in ``directory``; no arrays loaded."""
    directory = pathlib.Path(directory).absolute()
    if not directory.is_dir():
        raise CheckpointError(f"checkpoint directory {directory} does not exist")
    options = ocp.CheckpointManagerOptions(read_only=True, create=False)
    with ocp.CheckpointManager(directory, item_handlers=_handlers(), options=options) as mngr:
        steps = sorted(mngr.all_steps())
        if not steps:
            raise CheckpointError(f"no checkpoint found in {directory}")
        if step is None:
            step = steps[-1]
        elif step not in steps:
            raise CheckpointError(f"step {step} not found in {directory}; available steps: {steps}")
        out = mngr.restore(step, args=ocp.args.Composite(config=ocp.args.JsonRestore()))
        return dict(out["config"])


# ----------------------------------------------------------------------------- policy export
def _policy_path(path) -> pathlib.Path:
    path = pathlib.Path(path)
    return path / POLICY_FILENAME if path.is_dir() else path


def _policy_digest(payload: bytes, config_text: str) -> str:
    return hashlib.sha256(payload + config_text.encode()).hexdigest()


def export_policy(path, params, model_config: dict) -> pathlib.Path:
    """Write ``params`` + ``model_config`` atomically to one msgpack file; return its path.

    ``path`` may be a file name or an existing directory (then ``policy.msgpack`` inside it).
    """
    path = _policy_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = jax.tree.map(np.asarray, jax.device_get(flax.serialization.to_state_dict(params)))
    payload = flax.serialization.msgpack_serialize(state)
    config_text = json.dumps(model_config)
    blob = flax.serialization.msgpack_serialize(
        {
            "format": POLICY_FORMAT,
            "version": POLICY_VERSION,
            "model_config": config_text,
            "sha256": _policy_digest(payload, config_text),
            "payload": payload,
        }
    )
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_policy(path, target=None) -> tuple[Any, dict]:
    """Load an exported policy: ``(params, model_config)``.

    With ``target``, shapes/dtypes are checked per key path and the params are returned in the
    target's structure (``flax.serialization.from_state_dict``).
    """
    path = _policy_path(path)
    if not path.is_file():
        raise CheckpointError(f"policy file {path} does not exist or is not a file")
    try:
        blob = flax.serialization.msgpack_restore(path.read_bytes())
    except Exception as e:  # msgpack raises many types
        raise CheckpointError(f"policy file {path} is not valid msgpack: {e}") from e
    if not isinstance(blob, dict) or blob.get("format") != POLICY_FORMAT:
        raise CheckpointError(f"{path} is not an {POLICY_FORMAT!r} file")
    if blob.get("version") not in (1, POLICY_VERSION):
        raise CheckpointError(
            f"{path} has policy format version {blob.get('version')!r}; "
            f"this code reads versions 1 and {POLICY_VERSION}"
        )
    try:
        if blob["version"] == 1:
            model_config, params = json.loads(blob["model_config"]), blob["params"]
        else:
            payload, config_text = blob["payload"], blob["model_config"]
            if _policy_digest(payload, config_text) != blob["sha256"]:
                raise CheckpointError(f"policy file {path} is corrupt: the sha256 of its "
                                      f"payload differs from its header (re-export it)")
            model_config = json.loads(config_text)
            params = flax.serialization.msgpack_restore(payload)
    except CheckpointError:
        raise
    except Exception as e:  # noqa: BLE001 - msgpack and json raise many types
        raise CheckpointError(f"{path} is malformed: {e!r}") from e
    if target is None:
        return params, model_config

    def flat(tree):
        return {
            _path_str(p): _leaf_info(x) for p, x in jax.tree_util.tree_flatten_with_path(tree)[0]
        }

    _compare(flat(params), flat(flax.serialization.to_state_dict(target)), f"policy {path}")
    return flax.serialization.from_state_dict(target, params), model_config
