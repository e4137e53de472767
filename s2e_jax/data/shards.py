"""Trajectory shards: ArrayRecord frame files, an index, and a checksummed manifest.

A shard folder holds::

    frames-00000.array_record ...   one record per frame (group_size 1): JPEG bytes, or raw
                                     uint8 HxWx3 bytes for small frames (``encoding``)
    index.npz                        trajectory offsets, poses, timestamps, dataset ids, ...
    rejects.jsonl                    quarantined trajectories with their reasons
    MANIFEST.json                    format, counts, datasets, and the sha256 of every file

Frames are numbered globally in file order; trajectory ``i`` owns frames
``offsets[i]:offsets[i+1]``. The reader verifies the manifest first and names the missing or
corrupt file; a frame that fails to decode names its shard and record.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import shutil
import threading
from collections.abc import Iterable

import cv2
import numpy as np

from s2e_jax.data.record import RATE_HZ, Trajectory, resample, validate

FORMAT = "s2e-shards"
VERSION = 1


class ShardError(ValueError):
    """A missing, corrupt or inconsistent shard file (the message names it)."""


class ConversionError(RuntimeError):
    """Too many trajectories were rejected."""


def sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def encode_jpeg(frame: np.ndarray, quality: int = 90) -> bytes:
    ok, buf = cv2.imencode(".jpg", frame[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray | None:
    if not data:
        return None
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error:
        return None
    return None if img is None else img[..., ::-1].copy()


RAW_MAX_PIXELS = 96 * 96      # "auto": raw records up to this size, JPEG above


SHARD_FILES = ("MANIFEST.json", "index.npz", "rejects.jsonl")   # besides frames-*.array_record


def staging_dir(dst: pathlib.Path) -> pathlib.Path:
    """Where a conversion into ``dst`` writes before it is complete: a hidden sibling."""
    return dst.parent / f".{dst.name}.partial"


class ShardWriter:
    """Append trajectories; ``close()`` writes the index and the manifest, then moves the
    complete folder into place.

    Everything is written to :func:`staging_dir` first; ``dst`` is not touched until
    ``close()`` has a valid, complete set of files, so a failed or killed conversion leaves
    what ``dst`` held before as it was (``abort()`` removes the staging folder; a later
    writer removes a stale one). Refuses a folder that already holds a manifest unless
    ``overwrite``. ``encoding``: ``jpeg``, ``raw`` or ``auto`` (raw for frames up to 96x96,
    where JPEG decoding would dominate the loader, JPEG above).
    """

    def __init__(self, dst: str | os.PathLike, *, frames_per_shard: int = 4096,
                 overwrite: bool = False, jpeg_quality: int = 90, encoding: str = "auto"):
        if encoding not in ("auto", "jpeg", "raw"):
            raise ValueError(f"encoding must be auto, jpeg or raw, got {encoding!r}")
        self.encoding = encoding
        from array_record.python import array_record_module as arm

        self._arm = arm
        self.dst = pathlib.Path(dst)
        if (self.dst / "MANIFEST.json").exists() and not overwrite:
            raise ShardError(f"{self.dst} already holds shards (MANIFEST.json); "
                             "pass overwrite to replace them")
        if self.dst.exists() and not self.dst.is_dir():
            raise ShardError(f"{self.dst} exists and is not a folder")
        self.stage = staging_dir(self.dst)
        shutil.rmtree(self.stage, ignore_errors=True)     # left by a killed conversion
        self.stage.mkdir(parents=True)
        self.frames_per_shard = frames_per_shard
        self.quality = jpeg_quality
        self._writer = None
        self._shard = -1
        self._in_shard = 0
        self._files: list[str] = []
        self._offsets = [0]
        self._pos, self._yaw, self._ts = [], [], []
        self._ds, self._spacing, self._names = [], [], []
        self._datasets: dict[str, int] = {}
        self._rejects: list[dict] = []
        self._image_size: tuple[int, int] | None = None

    def _next_shard(self):
        self._close_writer()
        self._shard += 1
        name = f"frames-{self._shard:05d}.array_record"
        self._files.append(name)
        self._writer = self._arm.ArrayRecordWriter(str(self.stage / name), "group_size:1")
        self._in_shard = 0

    def reject(self, name: str, reason: str) -> None:
        self._rejects.append({"trajectory": name, "reason": reason})

    def add(self, t: Trajectory) -> bool:
        """Validate and append ``t`` (already at 5 Hz); invalid ones are quarantined."""
        reason = validate(t)
        if reason is None and self._image_size is not None \
                and tuple(t.frames.shape[1:3]) != self._image_size:
            reason = f"frame size {tuple(t.frames.shape[1:3])} != {self._image_size}"
        if reason is not None:
            self.reject(t.name, reason)
            return False
        self._image_size = tuple(t.frames.shape[1:3])
        if self.encoding == "auto":
            h, w = self._image_size
            self.encoding = "raw" if h * w <= RAW_MAX_PIXELS else "jpeg"
        for frame in t.frames:
            if self._writer is None or self._in_shard >= self.frames_per_shard:
                self._next_shard()
            record = (np.ascontiguousarray(frame).tobytes() if self.encoding == "raw"
                      else encode_jpeg(frame, self.quality))
            try:
                self._writer.write(record)
            except (RuntimeError, OSError) as e:    # array_record reports a full disk so
                raise ShardError(f"{self.stage / self._files[-1]}: write failed ({e}); is the "
                                 f"disk full? {self.dst} is left as it was") from None
            self._in_shard += 1
        self._offsets.append(self._offsets[-1] + len(t))
        self._pos.append(t.positions.astype(np.float64))   # UTM-size coordinates need it
        self._yaw.append(t.yaw.astype(np.float32))
        self._ts.append(t.timestamps.astype(np.float64))
        self._ds.append(self._datasets.setdefault(t.dataset, len(self._datasets)))
        self._spacing.append(t.spacing)
        self._names.append(t.name)
        return True

    @property
    def accepted(self) -> int:
        return len(self._offsets) - 1

    @property
    def rejected(self) -> int:
        return len(self._rejects)

    def _close_writer(self):
        if self._writer is not None:
            writer, self._writer = self._writer, None
            try:
                writer.close()
            except (RuntimeError, OSError) as e:     # the buffered chunk could not be written
                raise ShardError(f"{self.stage / self._files[-1]}: write failed ({e}); is the "
                                 f"disk full? {self.dst} is left as it was") from None

    def close(self, extra: dict | None = None) -> pathlib.Path:
        """Write index, rejects and manifest, then move the folder into ``dst``."""
        self._close_writer()
        if self.accepted == 0:
            raise ConversionError(f"{self.dst}: no valid trajectory to write "
                                  f"({self.rejected} rejected)")
        cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)
        names = sorted(self._datasets, key=self._datasets.get)
        index = dict(offsets=np.asarray(self._offsets, np.int64), positions=cat(self._pos),
                     yaw=cat(self._yaw), timestamps=cat(self._ts),
                     traj_dataset=np.asarray(self._ds, np.int32),
                     traj_spacing=np.asarray(self._spacing, np.float32),
                     traj_names=np.asarray(self._names), dataset_names=np.asarray(names),
                     shard_sizes=np.asarray(self._shard_sizes(), np.int64))
        with open(self.stage / "index.npz", "wb") as f:
            np.savez(f, **index)
        self.write_rejects(self.stage / "rejects.jsonl")
        files = self._files + ["index.npz", "rejects.jsonl"]
        manifest = {
            "format": FORMAT, "version": VERSION, "rate_hz": RATE_HZ,
            "encoding": self.encoding,
            "image_size": list(self._image_size), "num_trajectories": self.accepted,
            "num_frames": int(self._offsets[-1]), "num_rejected": self.rejected,
            "datasets": {n: int(np.sum(np.asarray(self._ds) == i)) for i, n in enumerate(names)},
            "files": {n: {"sha256": sha256(self.stage / n),
                          "bytes": (self.stage / n).stat().st_size} for n in files},
            **(extra or {}),
        }
        (self.stage / "MANIFEST.json").write_text(json.dumps(manifest, indent=2) + "\n")
        self._commit(files)
        return self.dst

    def _commit(self, files: list[str]) -> None:
        """Replace ``dst``'s shard files by the staged ones, the old manifest removed first
        and the new one moved last: at no point does ``dst`` read as a complete folder of
        mixed files."""
        self.dst.mkdir(parents=True, exist_ok=True)
        (self.dst / "MANIFEST.json").unlink(missing_ok=True)
        for old in list(self.dst.glob("frames-*.array_record")) + [
                self.dst / n for n in SHARD_FILES[1:]]:
            old.unlink(missing_ok=True)
        for name in files:
            os.replace(self.stage / name, self.dst / name)
        os.replace(self.stage / "MANIFEST.json", self.dst / "MANIFEST.json")
        shutil.rmtree(self.stage, ignore_errors=True)

    def discard(self) -> None:
        """Drop the staged files (``dst`` untouched), also after a failed write."""
        try:
            self._close_writer()
        except ShardError:                  # closing a writer whose last write failed
            pass
        shutil.rmtree(self.stage, ignore_errors=True)

    def write_rejects(self, path: pathlib.Path) -> None:
        with open(path, "w") as f:
            for r in self._rejects:
                f.write(json.dumps(r) + "\n")

    def abort(self) -> pathlib.Path | None:
        """Drop the staged files; keep the reasons of the rejects (if any) where they can be
        read without touching ``dst``'s shards: ``dst/rejects.jsonl`` when ``dst`` holds no
        shard folder, else ``<dst>.rejects.jsonl`` beside it. Returns that path."""
        self.discard()
        if not self._rejects:
            return None
        if (self.dst / "MANIFEST.json").exists():
            path = self.dst.parent / f"{self.dst.name}.rejects.jsonl"
        else:
            self.dst.mkdir(parents=True, exist_ok=True)
            path = self.dst / "rejects.jsonl"
        self.write_rejects(path)
        return path

    def _shard_sizes(self) -> list[int]:
        total = self._offsets[-1]
        sizes = [self.frames_per_shard] * len(self._files)
        if sizes:
            sizes[-1] = total - self.frames_per_shard * (len(sizes) - 1)
        return sizes


def convert(trajectories: Iterable[Trajectory | tuple[str, str]], dst: str | os.PathLike, *,
            max_reject_fraction: float = 0.2, overwrite: bool = False,
            frames_per_shard: int = 4096, progress=None, extra: dict | None = None,
            encoding: str = "auto") -> dict:
    """Resample to 5 Hz, validate and shard. ``trajectories`` yields Trajectory objects or
    ``(name, reason)`` for sources that could not even be read. When all are read, raises
    ConversionError (no manifest written) if the rejected share exceeds
    ``max_reject_fraction``; rejects.jsonl lists the reasons either way."""
    w = ShardWriter(dst, frames_per_shard=frames_per_shard, overwrite=overwrite,
                    encoding=encoding)
    try:
        it = trajectories if progress is None else progress(trajectories)
        for t in it:
            if isinstance(t, tuple):
                w.reject(*t)
            else:
                reason = validate(t)
                w.add(resample(t) if reason is None else t)
        total = w.accepted + w.rejected
        if total == 0:
            raise ConversionError(f"no trajectory found in the source; {w.dst} left as it was")
        if w.accepted == 0 or w.rejected / total > max_reject_fraction:
            share = ("no valid trajectory" if w.accepted == 0
                     else f"more than {max_reject_fraction:.0%} rejected")
            raise ConversionError(f"{w.rejected} of {total} trajectories rejected ({share}); "
                                  f"reasons in {w.abort()}; {w.dst} left as it was")
        w.close(extra)
    except BaseException:
        w.discard()
        raise
    return json.loads((w.dst / "MANIFEST.json").read_text())


class ShardReader:
    """Random access to the frames and index of a shard folder (manifest verified)."""

    def __init__(self, src: str | os.PathLike, *, verify: bool = True):
        from array_record.python import array_record_module as arm

        self.src = pathlib.Path(src)
        mpath = self.src / "MANIFEST.json"
        if not mpath.is_file():
            raise ShardError(f"{self.src}: no MANIFEST.json (not a shard folder, or an "
                             "unfinished conversion)")
        try:
            self.manifest = json.loads(mpath.read_text())
        except json.JSONDecodeError as e:
            raise ShardError(f"{mpath}: corrupt manifest ({e})") from None
        if (not isinstance(self.manifest, dict) or self.manifest.get("format") != FORMAT
                or self.manifest.get("version") != VERSION or "files" not in self.manifest):
            raise ShardError(f"{mpath}: not an {FORMAT} v{VERSION} manifest")
        for name, meta in self.manifest["files"].items():
            p = self.src / name
            if not p.is_file():
                raise ShardError(f"{p}: listed in the manifest but missing")
            if p.stat().st_size != meta["bytes"] or (verify and sha256(p) != meta["sha256"]):
                raise ShardError(f"{p}: corrupt (size or sha256 differs from MANIFEST.json)")
        with np.load(self.src / "index.npz") as z:
            self.index = {k: z[k] for k in z.files}
        self.offsets = self.index["offsets"]
        self._files = sorted(n for n in self.manifest["files"] if n.endswith(".array_record"))
        self._sizes = self.index["shard_sizes"]
        self._starts = np.concatenate([[0], np.cumsum(self._sizes)])
        self._arm = arm
        self._readers: dict[int, object] = {}
        self._lock = threading.Lock()
        self._raw = self.manifest.get("encoding", "jpeg") == "raw"

    @property
    def num_trajectories(self) -> int:
        return len(self.offsets) - 1

    @property
    def num_frames(self) -> int:
        return int(self.offsets[-1])

    def dataset_of(self, traj: int) -> str:
        return str(self.index["dataset_names"][self.index["traj_dataset"][traj]])

    def _reader(self, shard: int):
        with self._lock:
            if shard not in self._readers:
                self._readers[shard] = self._arm.ArrayRecordReader(
                    str(self.src / self._files[shard]), "readahead_buffer_size:0")
            return self._readers[shard]

    def frame(self, i: int) -> np.ndarray:
        """Decoded RGB frame ``[H, W, 3] uint8`` of global frame ``i``."""
        return self.frames([i])[0]

    def frames(self, ids) -> list[np.ndarray]:
        """Decoded RGB frames ``[H, W, 3] uint8`` of global frames ``ids``, in order (one
        read call per shard: about 13 us a raw 64x64 record against 116 us one by one)."""
        ids = np.asarray(ids, np.int64).reshape(-1)
        bad = ids[(ids < 0) | (ids >= self.num_frames)]
        if len(bad):
            raise IndexError(f"frame {int(bad[0])} outside [0, {self.num_frames})")
        shards = np.searchsorted(self._starts, ids, side="right") - 1
        out: list[np.ndarray] = [None] * len(ids)          # type: ignore[list-item]
        for shard in np.unique(shards):
            rows = np.flatnonzero(shards == shard)
            recs = [int(i) for i in ids[rows] - self._starts[shard]]
            try:
                data = self._reader(int(shard)).read(recs)
            except Exception as e:  # noqa: BLE001 - re-raised with the location
                which = (f"record {recs[0]}" if len(recs) == 1
                         else f"records {min(recs)}..{max(recs)}")
                raise ShardError(f"{self.src / self._files[shard]}: cannot read {which} "
                                 f"({e})") from None
            for row, rec, d in zip(rows, recs, data, strict=True):
                out[row] = self._decode(int(shard), rec, d)
        return out

    def _decode(self, shard: int, rec: int, data: bytes) -> np.ndarray:
        if self._raw:
            h, w = self.manifest["image_size"]
            if len(data) != h * w * 3:
                raise ShardError(f"{self.src / self._files[shard]}: record {rec} has "
                                 f"{len(data)} bytes, a raw {h}x{w}x3 frame needs {h * w * 3}")
            return np.frombuffer(data, np.uint8).reshape(h, w, 3)
        img = decode_jpeg(data)
        if img is None:
            raise ShardError(f"{self.src / self._files[shard]}: record {rec} is not a "
                             "decodable JPEG")
        if list(img.shape[:2]) != list(self.manifest["image_size"]):
            raise ShardError(f"{self.src / self._files[shard]}: record {rec} is "
                             f"{img.shape[:2]}, manifest says {self.manifest['image_size']}")
        return img

    def close(self) -> None:
        for r in self._readers.values():
            r.close()
        self._readers.clear()

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_readers"] = {}
        d.pop("_arm", None)
        d.pop("_lock", None)
        return d

    def __setstate__(self, d):
        from array_record.python import array_record_module as arm

        self.__dict__.update(d)
        self._arm = arm
        self._lock = threading.Lock()
