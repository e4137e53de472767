"""Several devices and processes: ``jax.distributed`` start-up, the ``data`` mesh and its
shardings, global batches from each process's share, and the barriers and small collectives
between the processes of a ``jax.distributed`` run.

jax is imported inside the functions: ``s2e_jax.run`` (run folders, used by every command,
some without jax) imports this module.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import jax


_KEYS = ("frames", "goal_point", "goal_image", "waypoints", "velocity_scale")


@dataclasses.dataclass(frozen=True)
class DistributedConfig:
    """Several processes / hosts (``distributed.*`` of ``s2e pretrain`` and ``s2e finetune``):
    ``jax.distributed.initialize(coordinator, num_processes, process_id)``; empty / 0 / -1
    leave a value to JAX's auto-detection (SLURM, TPU, ...)."""

    enabled: bool = False
    coordinator: str = ""                 # host:port of process 0
    num_processes: int = 0
    process_id: int = -1


# what the jobs' configs named these keys before they had their own section
DISTRIBUTED_MOVED = {"distributed": "distributed.enabled",
                     **{f.name: f"distributed.{f.name}"
                        for f in dataclasses.fields(DistributedConfig) if f.name != "enabled"}}


def start_distributed(cfg: DistributedConfig) -> None:
    """Join the ``jax.distributed`` run ``cfg`` describes (nothing if not ``cfg.enabled``)."""
    if cfg.enabled:
        initialize_distributed(cfg.coordinator, cfg.num_processes, cfg.process_id)


def initialize_distributed(coordinator: str = "", num_processes: int = 0,
                           process_id: int = -1) -> None:
    """``jax.distributed.initialize`` once per process (CPU processes talk through gloo
    collectives); a later call, e.g. the next run of ``s2e sweep anchors``, is a no-op."""
    import jax

    if _distributed_initialized():
        return
    if jax.config.jax_platforms in ("cpu",) or (jax.config.jax_platforms or "").startswith(
            "cpu"):
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator or None, num_processes or None,
                               process_id if process_id >= 0 else None)


def _distributed_initialized() -> bool:
    import jax

    check = getattr(jax.distributed, "is_initialized", None)
    if check is not None:
        return bool(check())
    from jax._src import distributed  # older jax: no public check
    return distributed.global_state.client is not None


def data_mesh(devices: int = 0) -> jax.sharding.Mesh:
    """A 1-D mesh with the axis ``data`` over every device (all hosts), or over the first
    ``devices`` of them (the benchmarks' scaling rows)."""
    import jax

    return jax.sharding.Mesh(np.asarray(jax.devices()[:devices or None]), ("data",))


def shardings(mesh: jax.sharding.Mesh):
    """(batch sharding: split along ``data``; replicated sharding for parameters)."""
    from jax.sharding import NamedSharding, PartitionSpec

    return NamedSharding(mesh, PartitionSpec("data")), NamedSharding(mesh, PartitionSpec())


def device_batch(batch: dict, sharding=None, table: jax.Array | None = None) -> dict:
    """This process's numpy batch -> global arrays (split along the mesh's data axis).

    A batch of frame indices (loader ``frames="index"``) gathers its frames and goal images
    from ``table`` (the loader's frame table, on the device).
    """
    import jax
    import jax.numpy as jp

    keys = _KEYS if "frames" in batch else ("frame_index", "goal_index") + tuple(
        k for k in _KEYS if k not in ("frames", "goal_image"))
    if sharding is None:
        out = {k: jp.asarray(batch[k]) for k in keys}
    else:
        out = {k: jax.make_array_from_process_local_data(sharding, batch[k]) for k in keys}
    if "frame_index" in out:
        if table is None:
            raise ValueError("a batch of frame indices needs the frame table")
        out["frames"] = _gather(table, out.pop("frame_index"))
        out["goal_image"] = _gather(table, out.pop("goal_index"))
    return out


def _gather(table: jax.Array, index: jax.Array) -> jax.Array:
    return _gather_jit()(table, index)


@functools.cache
def _gather_jit():
    """The jitted ``_gather`` (built at the first call: this module imports jax lazily)."""
    import jax
    import jax.numpy as jp

    return jax.jit(lambda table, index: jp.take(table, index, axis=0))


def _processes() -> tuple[int, int]:
    """(index, count) of this process in a ``jax.distributed`` run; (0, 1) without jax."""
    import sys

    jax = sys.modules.get("jax")
    return (jax.process_index(), jax.process_count()) if jax is not None else (0, 1)


# Collectives between processes open their communicators lazily, at the first program
# that needs them, and gloo (JAX's CPU collectives) waits only 30 s there for the other
# processes (a fixed timeout in XLA). Processes that compile or build an env at different
# speeds (a loaded host, a cold compile cache) drift further apart than that. So every
# program with collectives first meets the other processes at a coordination-service
# barrier, whose timeout is ours.
_BARRIERS = itertools.count()
SYNC_TIMEOUT_S = 3600.0


def sync(name: str, timeout_s: float = SYNC_TIMEOUT_S) -> None:
    """Wait until every process of a ``jax.distributed`` run gets here (no-op in one
    process). Every process must call ``sync`` the same number of times, in the same order."""
    if _processes()[1] == 1:
        return
    from jax._src import distributed  # the client's barrier has no public wrapper

    distributed.global_state.client.wait_at_barrier(
        f"s2e:{next(_BARRIERS)}:{name}", int(timeout_s * 1000))


def synced(jitted, name: str):
    """``jitted`` (a ``jax.jit`` function) in one process. With several: a function that,
    for each new input signature, compiles ahead of time (``lower(...).compile()``), waits
    at ``sync(name)`` and only then runs, so that no process enters the program's
    collectives long after the others."""
    if _processes()[1] == 1:
        return jitted
    import jax

    compiled: dict = {}

    def call(*args):
        leaves, treedef = jax.tree.flatten(args)
        key = (treedef, tuple((getattr(x, "shape", None), str(getattr(x, "dtype", type(x))),
                               getattr(x, "sharding", None)) for x in leaves))
        if key not in compiled:
            compiled[key] = jitted.lower(*args).compile()
            sync(name)
        return compiled[key](*args)

    return call


def gathered(text: str) -> list[str]:
    """Every process's ``text``, in process order (``[text]`` in a one-process run)."""
    if _processes()[1] == 1:
        return [text]
    from jax.experimental import multihost_utils

    sync("gathered")

    b = np.frombuffer(text.encode(), np.uint8)
    n = int(np.max(multihost_utils.process_allgather(np.asarray([len(b)], np.int64))))
    raw = np.zeros(n + 1, np.uint8)
    raw[:len(b)] = b
    rows = np.asarray(multihost_utils.process_allgather(raw)).reshape(-1, n + 1)
    return [bytes(r[r != 0]).decode() for r in rows]


def agreed(text: str) -> str:
    """Process 0's ``text`` on every process of a ``jax.distributed`` run (a stop reason:
    all processes must leave a training loop at the same step); ``text`` otherwise."""
    return gathered(text)[0]
