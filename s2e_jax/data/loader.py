"""The training data loader: shard folders -> shuffled, mixed, decoded batches (grain).

Pipeline, per source (one shard folder each)::

    MapDataset.source(this process's sample indices)   # [process_index::process_count]
      .shuffle(seed_s).repeat(epochs)                  # a fresh permutation every epoch
      .map_with_index(-> (source, sample, epoch))
    MapDataset.mix(sources, weights)                   # deterministic interleave by weight

then over batch numbers (``Loader.keys`` is the mixed stream above)::

    MapDataset.range(batches)
      .map(batch j's keys -> one vectorised sample batch)   # poses -> robot frame, and with
                                                            # frames="decode" its 11 + 1 frames
                                                            # (read and decoded in threads)
      .to_iter_dataset(ReadOptions)                    # two batches ahead
      [.mp_prefetch(workers)]                          # grain worker processes

Batch ``j`` holds the samples that ``keys.to_iter_dataset().batch(B)[.mp_prefetch(W)]``
would: worker ``w = j % W`` of ``W`` takes the stream's samples ``w::W`` and batches them in
turn (its ``r = j // W``-th batch), a partial last batch per worker at the end of a finite
stream unless ``drop_remainder``. Batching before iterating saves grain's per-element
iteration, which cost about 100 us a sample, more than an index-mode sample itself (before
2026-12-24 the loader iterated samples; the same stream).

A *sample position* is every ``(trajectory, t)`` with ``t + horizon <= last index``; the
positions of a source are numbered globally (trajectory by trajectory). A sample is a pure
function of ``(seed, source, sample index, epoch)``: the goal offset is drawn from
``np.random.default_rng([seed, source, index, epoch])`` (so the goal changes between epochs;
the waypoints and frames do not). The batch stream is a pure function of the config, the
process index/count and ``workers`` (grain's worker processes each batch their own slice),
which is why ``get_state``/``set_state`` resume exactly and a changed stream is refused.

Sample (numpy; a batch has them along a leading axis)::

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
import sys
import time
from collections.abc import Iterator
from typing import Any, Literal

import numpy as np

from s2e_jax.data.record import to_robot_frame
from s2e_jax.data.shards import ShardReader

# 2 (2026-12-24): grain's ``next_index`` counts batches, not samples; a version 1 state is
# converted (the same stream position)
STATE_VERSION = 2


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
    threads: int = 16                      # frame-decode threads per process (frames="decode")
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

    def goal_offset(self, index: int, epoch: int) -> int:
        """The drawn goal offset (before clipping) of sample ``index`` in ``epoch``."""
        rng = np.random.default_rng([self.cfg.seed, self.source_id, int(index), int(epoch)])
        return int(rng.integers(self.cfg.goal_min, self.cfg.goal_max + 1))

    def samples(self, index: np.ndarray, epoch: np.ndarray) -> dict[str, np.ndarray]:
        """Samples ``index`` of ``epoch`` (both ``[n]``) -> every field but the images, with a
        leading ``[n]`` axis (``frame_index`` / ``goal_index`` are rows of the loader's frame
        table)."""
        cfg = self.cfg
        traj = np.searchsorted(self.starts, index, side="right") - 1
        t = index - self.starts[traj]
        a, n = self.offsets[traj], self.offsets[traj + 1] - self.offsets[traj]
        drawn = np.array([self.goal_offset(i, e) for i, e in zip(index, epoch, strict=True)],
                         np.int64).reshape(index.shape)
        g = np.minimum(t + drawn, n - 1)
        past = np.clip(t[:, None] + np.arange(-cfg.context, 1), 0, None)       # [n, k+1]
        now, yaw, sp = self.positions[a + t][:, None], self.yaw[a + t][:, None], self.spacing[traj]
        future = self.positions[(a + t)[:, None] + 1 + np.arange(cfg.horizon)]  # [n, T, 2]
        way = to_robot_frame(future, now, yaw) / sp[:, None, None]
        goal = to_robot_frame(self.positions[a + g][:, None], now, yaw)[:, 0] / sp[:, None]
        steps = np.diff(np.concatenate([np.zeros((len(index), 1, 2)), way], 1), axis=1)
        return {
            "goal_point": goal.astype(np.float32),
            "waypoints": way.astype(np.float32),
            "velocity_scale": np.linalg.norm(steps, axis=-1).mean(-1).astype(np.float32),
            "dataset_id": self.dataset[traj].astype(np.int32),
            "spacing": sp.astype(np.float32),
            "source_id": np.full(len(index), self.source_id, np.int32),
            "sample_index": index.astype(np.int32),
            "goal_offset": (g - t).astype(np.int32),
            "frame_index": (self.frame_base + a[:, None] + past).astype(np.int32),
            "goal_index": (self.frame_base + a + g).astype(np.int32),
        }


class _BatchDecode:
    """The grain map over batch numbers (picklable for workers): batch ``j`` holds the keys
    (``_Tag``'s triples) at positions ``w + W * (r * B + [0, B))`` of the mixed stream
    ``keys`` (``w = j % W``, ``r = j // W``, ``W = max(workers, 1)``, below ``length``): the
    samples that worker ``w`` puts in its ``r``-th batch; with ``frames="decode"`` their
    frames read in ``threads`` threads."""

    def __init__(self, keys, sources: list[_Source], workers: int, batch: int, length: int,
                 frames: str, threads: int):
        self.keys, self.sources = keys, sources
        self.workers, self.batch, self.length = max(workers, 1), batch, length
        self.frames, self.threads = frames, threads
        self._pool = None

    def __getstate__(self):
        return {**self.__dict__, "_pool": None}      # a thread pool does not pickle

    def __call__(self, j: int) -> dict[str, np.ndarray]:
        w, r = j % self.workers, j // self.workers
        pos = w + self.workers * (r * self.batch + np.arange(self.batch))
        trip = np.array([self.keys[int(p)] for p in pos[pos < self.length]], np.int64)
        parts = {}
        for s in np.unique(trip[:, 0]):
            rows = np.flatnonzero(trip[:, 0] == s)
            parts[int(s)] = rows, self.sources[int(s)].samples(trip[rows, 1], trip[rows, 2])
        _, first = next(iter(parts.values()))
        out = {k: np.empty((len(trip),) + v.shape[1:], v.dtype) for k, v in first.items()}
        for rows, sample in parts.values():
            for k, v in sample.items():
                out[k][rows] = v
        if self.frames == "decode":
            past, goal = out.pop("frame_index"), out.pop("goal_index")
            ids, inv = np.unique(np.concatenate([past.ravel(), goal]), return_inverse=True)
            images = np.stack(self._read(ids))[inv]                # every frame read once
            out["frames"] = images[:past.size].reshape(past.shape + images.shape[1:])
            out["goal_image"] = images[past.size:]
        return out

    def _read(self, ids: np.ndarray) -> list[np.ndarray]:
        """Frame-table rows ``ids`` (sorted) -> their decoded frames: each source's in
        ``threads`` chunks, a chunk one ``ShardReader.frames`` call."""
        from concurrent.futures import ThreadPoolExecutor

        bases = np.array([src.frame_base for src in self.sources])
        which = np.searchsorted(bases, ids, side="right") - 1
        jobs = [(self.sources[s].reader, chunk - bases[s]) for s in np.unique(which)
                for chunk in np.array_split(ids[which == s], self.threads) if len(chunk)]
        if self.threads > 1 and self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads)
        run = map if self._pool is None else self._pool.map
        return [f for part in run(lambda job: job[0].frames(job[1]), jobs) for f in part]

    def close(self) -> None:
        """Shuts the frame-reading thread pool down (frames="decode" in this process)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


def _num_batches(length: int, workers: int, batch: int, drop_remainder: bool) -> int:
    """Batches of a stream of ``length`` samples that ``workers`` workers (0: none) each
    batch from their slice ``w::W``."""
    w = max(workers, 1)
    per = [len(range(k, length, w)) for k in range(min(w, length))]
    return sum(n // batch if drop_remainder else -(-n // batch) for n in per)


def _v1_state(state: Any, batch: int) -> Any:
    """A version 1 grain state (samples in ``next_index``) in batches."""
    if isinstance(state, dict):
        return {k: (-(-v // batch) if k == "next_index" and isinstance(v, int)
                    else _v1_state(v, batch)) for k, v in state.items()}
    if isinstance(state, list):
        return [_v1_state(v, batch) for v in state]
    return state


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
    ``keys``: the mixed stream of ``(source, sample, epoch)`` triples (a grain MapDataset)
    that the batches are drawn from (module docstring).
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
        self.keys = ds
        b = self.local_batch_size
        n = sys.maxsize if cfg.epochs == 0 else len(ds)
        count = n if cfg.epochs == 0 else _num_batches(n, cfg.workers, b, cfg.drop_remainder)
        self._decode = _BatchDecode(ds, self.sources, cfg.workers, b, n, cfg.frames,
                                    cfg.threads)
        batches = grain.MapDataset.range(count).map(self._decode)
        # the batch map in one thread (more only contend for the GIL; the decode mode reads
        # frames in its own threads), two batches ahead
        it = batches.to_iter_dataset(grain.ReadOptions(num_threads=1, prefetch_buffer_size=2))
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
        if not isinstance(state, dict) or state.get("version") not in (1, STATE_VERSION):
            raise ValueError(f"loader state: not a v1 or v{STATE_VERSION} loader state")
        mine, theirs = self._stream_key(), state.get("stream", {})
        diff = sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
        if diff:
            raise ValueError("loader state: saved for a different data stream (differs in "
                             + ", ".join(f"{k}: {theirs.get(k)!r} -> {mine.get(k)!r}"
                                         for k in diff) + ")")
        grain_state = state["grain"]
        if state["version"] == 1:
            grain_state = _v1_state(grain_state, self.local_batch_size)
        self._iterator().set_state(grain_state)

    def close(self) -> None:
        if self._iter is not None and hasattr(self._iter, "close"):
            self._iter.close()
        self._iter = None
        self._decode.close()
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
            for i in range(0, src.reader.num_frames, 4096):
                ids = np.arange(i, min(i + 4096, src.reader.num_frames))
                table[src.frame_base + ids] = np.stack(src.reader.frames(ids))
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
    """Loader throughput: time ``batches`` batches after a warm-up of one batch per worker
    process (each makes its first batch only once started: timing from the first batch
    alone counts the others' start-up)."""
    with make_loader(cfg) as loader:
        t0 = time.perf_counter()
        next(loader)
        first = time.perf_counter() - t0
        warmup = max(cfg.workers, 1)
        for _ in range(warmup - 1):
            next(loader)
        t0 = time.perf_counter()
        for _ in range(batches):
            next(loader)
        dt = time.perf_counter() - t0
        n = batches * loader.local_batch_size
    return {"samples_per_s": n / dt, "batches_per_s": batches / dt, "seconds": dt,
            "first_batch_s": first, "warmup_batches": warmup, "batches": batches,
            "batch_size": loader.local_batch_size,
            "workers": cfg.workers, "threads": cfg.threads}
