"""The training data loader: shard folders -> shuffled, mixed, decoded batches (grain).

Pipeline, per source (one shard folder each)::

    MapDataset.source(this process's sample indices)   # [process_index::process_count]
      .shuffle(seed_s).repeat(epochs)                  # a fresh permutation every epoch
      .map_with_index(-> (source, sample, epoch))
    MapDataset.mix(sources, weights)                   # deterministic interleave by weight
      .map(decode a sample)                            # 11 + 1 JPEGs, poses -> robot frame
      .to_iter_dataset(ReadOptions)                    # decode in threads, prefetch
      .batch(local batch size)
      [.mp_prefetch(workers)]                          # grain worker processes

A *sample position* is every ``(trajectory, t)`` with ``t + horizon <= last index``; the
positions of a source are numbered globally (trajectory by trajectory). A sample is a pure
function of ``(seed, source, sample index, epoch)``: the goal offset is drawn from
``np.random.default_rng([seed, source, index, epoch])`` (so the goal changes between epochs;
the waypoints and frames do not). The batch stream is a pure function of the config, the
process index/count and ``workers`` (grain's worker processes each batch their own slice),
which is why ``get_state``/``set_state`` resume exactly and a changed stream is refused.

Sample (numpy, decoded before batching; a batch stacks them along a leading axis)::

    frames          [context+1, H, W, 3] uint8   past frames then the current, oldest first;
                                                  padded at a trajectory start with frame 0
    goal_image      [H, W, 3] uint8              frame at the goal index
      (with ``frames="index"`` instead: frame_index [context+1] int32 and goal_index []
       int32, rows of ``Loader.frame_table()``)
    goal_point      [2] float32                  goal position, current robot frame / spacing
    waypoints       [horizon, 2] float32         next positions, current robot frame / spacing
    velocity_scale  [] float32                   mean_k ||w_k - w_{k-1}||, w_0 = 0
    dataset_id      [] int32                     index into ``Loader.dataset_names``
    spacing         [] float32                   the dataset's metric waypoint spacing (m)
    source_id       [] int32                     index into ``cfg.sources``
    sample_index    [] int32                     sample position within the source
    goal_offset     [] int32                     goal index - t (after clipping)
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Iterator
from typing import Any, Literal

import numpy as np

from s2e_jax.data.record import to_robot_frame
from s2e_jax.data.shards import ShardReader

STATE_VERSION = 1


@dataclasses.dataclass(frozen=True)
class LoaderConfig:
    sources: tuple[str, ...] = ()          # shard folders (see data/shards.py)
    # Mixing weight per source; empty = proportional to each source's number of sample
    # positions (i.e. uniform over all samples). A weight of 0 leaves that source out.
    weights: tuple[float, ...] = ()
    batch_size: int = 256                  # global batch; each process gets batch/processes
    context: int = 10                      # past frames at 5 Hz (plus the current one)
    horizon: int = 10                      # future waypoints
    goal_min: int = 5                      # goal offset range in steps ahead (inclusive),
    goal_max: int = 40                     # clipped to the trajectory end
    seed: int = 0
    workers: int = 0                       # grain worker processes; 0 = in this process
    drop_remainder: bool = True            # only matters for a finite stream (epochs > 0)
    epochs: int = 0                        # passes over the data; 0 = repeat forever
    threads: int = 16                      # decode threads per process (grain ReadOptions)
    verify: bool = False                   # sha256 every shard file on open (slow when large;
                                           # sizes and the manifest are always checked)
    # "decode": samples carry their frames; "index": samples carry row indices into
    # ``Loader.frame_table()`` (every frame of every source, decoded once) and the consumer
    # gathers them, e.g. from a device-resident copy (pretraining does): no per-sample reads,
    # and worker processes ship indices instead of frames
    frames: Literal["decode", "index"] = "decode"


# ---------------------------------------------------------------------------------------------
# One source: the index arithmetic and the decoding of one sample.


class _Source:
    """A shard folder's sample positions and the decoding of one sample."""

    def __init__(self, path: str, source_id: int, cfg: LoaderConfig, reader: ShardReader,
                 dataset_ids: np.ndarray, frame_base: int = 0):
        self.path = path
        self.frame_base = frame_base          # this source's first row in the frame table
        self.source_id = source_id
        self.reader = reader
        ix = self.reader.index
        self.offsets = ix["offsets"].astype(np.int64)
        self.positions = ix["positions"].astype(np.float64)
        self.yaw = ix["yaw"].astype(np.float64)
        self.spacing = ix["traj_spacing"].astype(np.float64)
        # Dataset id per trajectory, in the loader's global numbering.
        self.dataset = dataset_ids[ix["traj_dataset"]].astype(np.int32)
        lengths = np.diff(self.offsets)
        counts = np.maximum(lengths - cfg.horizon, 0)
        self.starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.num_samples = int(self.starts[-1])
        if self.num_samples == 0:
            raise ValueError(
                f"source {path!r}: no valid sample (all {len(lengths)} trajectories have "
                f"<= horizon={cfg.horizon} steps; the longest has {int(lengths.max())})")
        self.image_size = tuple(int(v) for v in self.reader.manifest["image_size"])
        self.cfg = cfg

    def locate(self, index: int) -> tuple[int, int]:
        """Sample index -> (trajectory, t)."""
        traj = int(np.searchsorted(self.starts, index, side="right") - 1)
        return traj, int(index - self.starts[traj])

    def goal_offset(self, index: int, epoch: int) -> int:
        """The drawn goal offset (before clipping) of sample ``index`` in ``epoch``."""
        rng = np.random.default_rng([self.cfg.seed, self.source_id, int(index), int(epoch)])
        return int(rng.integers(self.cfg.goal_min, self.cfg.goal_max + 1))

    def sample(self, index: int, epoch: int) -> dict[str, np.ndarray]:
        cfg = self.cfg
        traj, t = self.locate(index)
        a, n = int(self.offsets[traj]), int(self.offsets[traj + 1] - self.offsets[traj])
        g = min(t + self.goal_offset(index, epoch), n - 1)
        past = np.clip(np.arange(t - cfg.context, t + 1), 0, None)
        pos, yaw, sp = self.positions[a:a + n], float(self.yaw[a + t]), float(self.spacing[traj])
        way = to_robot_frame(pos[t + 1:t + 1 + cfg.horizon], pos[t], yaw) / sp
        goal = to_robot_frame(pos[g], pos[t], yaw) / sp
        steps = np.diff(np.concatenate([np.zeros((1, 2)), way]), axis=0)
        out = {
            "goal_point": goal.astype(np.float32),
            "waypoints": way.astype(np.float32),
            "velocity_scale": np.float32(np.linalg.norm(steps, axis=-1).mean()),
            "dataset_id": np.int32(self.dataset[traj]),
            "spacing": np.float32(sp),
            "source_id": np.int32(self.source_id),
            "sample_index": np.int32(index),
            "goal_offset": np.int32(g - t),
        }
        if cfg.frames == "index":
            base = self.frame_base + a
            out["frame_index"] = (base + past).astype(np.int32)
            out["goal_index"] = np.int32(base + g)
            return out
        cache: dict[int, np.ndarray] = {}

        def frame(i: int) -> np.ndarray:
            if i not in cache:
                cache[i] = self.reader.frame(a + i)
            return cache[i]

        out["frames"] = np.stack([frame(int(i)) for i in past])
        out["goal_image"] = frame(g)
        return out


class _Decode:
    """The grain map over ``(source, sample, epoch)`` triples (picklable for workers)."""

    def __init__(self, sources: list[_Source]):
        self.sources = sources

    def __call__(self, key: tuple[int, int, int]) -> dict[str, np.ndarray]:
        s, i, e = key
        return self.sources[s].sample(i, e)


class _Tag:
    """map_with_index: stream position -> epoch of a repeated, shuffled per-source stream."""

    def __init__(self, source_id: int, n: int):
        self.source_id, self.n = source_id, n

    def __call__(self, pos: int, sample: Any) -> tuple[int, int, int]:
        return self.source_id, int(sample), int(pos) // self.n


# ---------------------------------------------------------------------------------------------
# The loader.


def _validate(cfg: LoaderConfig) -> None:
    if not cfg.sources:
        raise ValueError("sources: no shard folder given")
    if cfg.weights and len(cfg.weights) != len(cfg.sources):
        raise ValueError(f"weights: {len(cfg.weights)} given for {len(cfg.sources)} sources "
                         f"(one per source, or empty for proportional mixing)")
    if any(not math.isfinite(w) or w < 0 for w in cfg.weights):
        raise ValueError(f"weights: must be finite and >= 0, got {list(cfg.weights)}")
    if cfg.weights and not any(w > 0 for w in cfg.weights):
        raise ValueError(f"weights: all zero {list(cfg.weights)}")
    checks = {"batch_size": cfg.batch_size >= 1, "context": cfg.context >= 0,
              "horizon": cfg.horizon >= 1, "goal_min": 0 <= cfg.goal_min <= cfg.goal_max,
              "workers": cfg.workers >= 0, "epochs": cfg.epochs >= 0,
              "threads": cfg.threads >= 1, "seed": 0 <= cfg.seed < 2**32}
    for key, ok in checks.items():
        if not ok:
            raise ValueError(f"{key}: invalid value {getattr(cfg, key)!r}")


def _sub_seed(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


class Loader:
    """Iterable over batches (dicts of numpy arrays with a leading batch axis).

    ``get_state()`` is a JSON-ready dict; ``set_state(state)`` on a loader built from the same
    config (same process index/count) makes the next batch the one that followed the state.
    """

    def __init__(self, cfg: LoaderConfig, *, process_index: int | None = None,
                 process_count: int | None = None):
        import grain

        _validate(cfg)
        if process_index is None or process_count is None:
            import jax

            process_index = jax.process_index() if process_index is None else process_index
            process_count = jax.process_count() if process_count is None else process_count
        if not 0 <= process_index < process_count:
            raise ValueError(f"process_index {process_index} outside [0, {process_count})")
        if cfg.batch_size % process_count:
            raise ValueError(f"batch_size: {cfg.batch_size} is not divisible by the "
                             f"{process_count} processes")
        self.cfg = cfg
        self.process_index, self.process_count = process_index, process_count
        self.local_batch_size = cfg.batch_size // process_count

        # Global dataset ids: dataset names in order of first appearance over the sources.
        names: list[str] = []
        readers = []
        for path in cfg.sources:
            r = ShardReader(path, verify=cfg.verify)
            readers.append(r)
            names += [str(n) for n in r.index["dataset_names"] if str(n) not in names]
        self.dataset_names = tuple(names)
        self.sources: list[_Source] = []
        base = 0
        for s, (path, r) in enumerate(zip(cfg.sources, readers, strict=True)):
            ids = np.asarray([names.index(str(n)) for n in r.index["dataset_names"]], np.int32)
            self.sources.append(_Source(path, s, cfg, r, ids, frame_base=base))
            base += r.num_frames
        self.num_frames = base
        sizes = {src.image_size for src in self.sources}
        if len(sizes) > 1:
            raise ValueError("sources: frame sizes differ: " + ", ".join(
                f"{src.path} {src.image_size}" for src in self.sources))
        self.image_size = self.sources[0].image_size
        self.num_samples = tuple(src.num_samples for src in self.sources)

        weights = cfg.weights or tuple(float(n) for n in self.num_samples)
        streams, mix_w = [], []
        for s, src in enumerate(self.sources):
            if weights[s] == 0:
                continue
            local = np.arange(process_index, src.num_samples, process_count, dtype=np.int64)
            if len(local) == 0:
                raise ValueError(f"source {src.path!r}: {src.num_samples} samples, none for "
                                 f"process {process_index} of {process_count}")
            ds = grain.MapDataset.source(local).shuffle(seed=_sub_seed(cfg.seed, s))
            ds = ds.repeat(cfg.epochs or None).map_with_index(_Tag(s, len(local)))
            streams.append(ds)
            mix_w.append(float(weights[s]))
        self.weights = tuple(float(w) for w in weights)
        ds = streams[0] if len(streams) == 1 else grain.MapDataset.mix(streams, mix_w)
        # Decoding is a MapDataset map so that the ReadOptions threads run it in parallel
        # (a map after to_iter_dataset would run in the consuming thread).
        ds = ds.map(_Decode(self.sources))
        buffer = max(2 * self.local_batch_size, cfg.threads)
        it = ds.to_iter_dataset(grain.ReadOptions(num_threads=cfg.threads,
                                                  prefetch_buffer_size=buffer))
        it = it.batch(self.local_batch_size, drop_remainder=cfg.drop_remainder)
        if cfg.workers > 0:
            it = it.mp_prefetch(grain.MultiprocessingOptions(num_workers=cfg.workers,
                                                             per_worker_buffer_size=2))
        self._dataset = it
        self._iter = None

    # -- iteration and state ------------------------------------------------------------------

    def _iterator(self):
        if self._iter is None:
            self._iter = iter(self._dataset)
        return self._iter

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        return self

    def __next__(self) -> dict[str, np.ndarray]:
        return next(self._iterator())

    def _stream_key(self) -> dict[str, Any]:
        c = self.cfg
        return {"sources": list(c.sources), "weights": list(self.weights),
                "batch_size": c.batch_size, "context": c.context, "horizon": c.horizon,
                "goal_min": c.goal_min, "goal_max": c.goal_max, "seed": c.seed,
                "workers": c.workers, "epochs": c.epochs, "drop_remainder": c.drop_remainder,
                "process_index": self.process_index, "process_count": self.process_count,
                "num_samples": list(self.num_samples)}

    def get_state(self) -> dict[str, Any]:
        """The position in the stream, JSON-ready (saved in checkpoints)."""
        state = self._iterator().get_state()
        return {"version": STATE_VERSION, "stream": self._stream_key(),
                "grain": json.loads(json.dumps(state))}

    def set_state(self, state: dict[str, Any]) -> None:
        """Resume at ``state`` (from :meth:`get_state` of a loader with the same config)."""
        if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
            raise ValueError(f"loader state: not a v{STATE_VERSION} loader state")
        mine, theirs = self._stream_key(), state.get("stream", {})
        diff = sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
        if diff:
            raise ValueError("loader state: saved for a different data stream (differs in "
                             + ", ".join(f"{k}: {theirs.get(k)!r} -> {mine.get(k)!r}"
                                         for k in diff) + ")")
        self._iterator().set_state(state["grain"])

    def close(self) -> None:
        if self._iter is not None and hasattr(self._iter, "close"):
            self._iter.close()
        self._iter = None
        for src in self.sources:
            src.reader.close()

    def __enter__(self) -> Loader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def frame_table(self) -> np.ndarray:
        """Every frame of every source, decoded: ``[num_frames, H, W, 3] uint8``, rows in the
        order of ``frame_index`` / ``goal_index`` (``frames="index"``)."""
        h, w = self.image_size
        table = np.empty((self.num_frames, h, w, 3), np.uint8)
        for src in self.sources:
            for i in range(src.reader.num_frames):
                table[src.frame_base + i] = src.reader.frame(i)
        return table

    # -- shapes ---------------------------------------------------------------------------------

    def element_spec(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """``{key: (shape, dtype)}`` of a batch (leading axis: ``local_batch_size``)."""
        c, (h, w), b = self.cfg, self.image_size, self.local_batch_size
        spec = {"frames": ((c.context + 1, h, w, 3), np.uint8), "goal_image": ((h, w, 3), np.uint8),
                "goal_point": ((2,), np.float32), "waypoints": ((c.horizon, 2), np.float32),
                "velocity_scale": ((), np.float32), "dataset_id": ((), np.int32),
                "spacing": ((), np.float32), "source_id": ((), np.int32),
                "sample_index": ((), np.int32), "goal_offset": ((), np.int32)}
        if c.frames == "index":
            del spec["frames"], spec["goal_image"]
            spec.update(frame_index=((c.context + 1,), np.int32), goal_index=((), np.int32))
        return {k: ((b, *shape), np.dtype(dt)) for k, (shape, dt) in spec.items()}


def make_loader(cfg: LoaderConfig, *, process_index: int | None = None,
                process_count: int | None = None) -> Loader:
    """The loader for ``cfg``; process index/count default to JAX's (overridable for tests)."""
    return Loader(cfg, process_index=process_index, process_count=process_count)


def benchmark(cfg: LoaderConfig, batches: int = 20) -> dict[str, float]:
    """Loader throughput: time ``batches`` batches after one warm-up batch."""
    with make_loader(cfg) as loader:
        t0 = time.perf_counter()
        next(loader)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(batches):
            next(loader)
        dt = time.perf_counter() - t0
        n = batches * loader.local_batch_size
    return {"samples_per_s": n / dt, "batches_per_s": batches / dt, "seconds": dt,
            "first_batch_s": first, "batches": batches, "batch_size": loader.local_batch_size,
            "workers": cfg.workers, "threads": cfg.threads}
