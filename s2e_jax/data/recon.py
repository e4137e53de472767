"""RECON HDF5 files -> :class:`Trajectory`.

Each ``*.hdf5`` file of the RECON release is one trajectory::

    jackal/position   [T, 3] float   (x, y, z; x, y are used)
    jackal/yaw        [T]    float
    images/rgb_left   [T]    JPEG bytes (variable-length uint8 arrays, or bytes)

RECON stores no timestamps, so the sampling rate is a configuration value (``rate_hz``).
It is checked against the data: the implied median speed, ``median(|dp|) * rate_hz``, must
lie in ``speed_range`` (m/s), else the file is rejected with the implied speed in the reason
(a wrong rate would silently rescale every velocity). A file that cannot be read yields
``(name, reason)``; one bad file never raises.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Iterator

import numpy as np

from s2e_jax.data.datasets import dataset_info
from s2e_jax.data.gnm import (
    Item,
    as_poses,
    check_image_size,
    check_rate,
    decode_image,
    stack_frames,
)
from s2e_jax.data.record import Trajectory, wrap

DATASET = "recon"
KEYS = ("jackal/position", "jackal/yaw", "images/rgb_left")


def _as_bytes(el) -> bytes:
    if isinstance(el, bytes):          # also np.bytes_ (fixed-length "S" datasets)
        return bytes(el)
    if isinstance(el, np.void):        # opaque datasets
        return el.tobytes()
    arr = np.asarray(el)
    if arr.dtype == object:            # a nested vlen element
        return b"".join(_as_bytes(x) for x in arr.reshape(-1))
    if arr.dtype != np.uint8:
        raise ValueError(f"image element has dtype {arr.dtype}, expected uint8 bytes")
    return arr.tobytes()


def implied_speed(pos: np.ndarray, rate_hz: float) -> float:
    """Median step length times the rate (m/s)."""
    return float(np.median(np.linalg.norm(np.diff(pos, axis=0), axis=-1)) * rate_hz)


def _load(path: pathlib.Path, name: str, spacing: float, rate: float,
          image_size: tuple[int, int] | None, speed_range: tuple[float, float]) -> Item:
    import h5py

    try:
        f = h5py.File(path, "r")
    except Exception as e:  # noqa: BLE001 - not HDF5, truncated, unreadable
        return name, f"unreadable HDF5 file ({type(e).__name__}: {e})"
    with f:
        missing = [k for k in KEYS if k not in f]
        if missing:
            return name, f"missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)}"
        try:
            position, yaw_raw = f["jackal/position"][()], f["jackal/yaw"][()]
        except Exception as e:  # noqa: BLE001
            return name, f"cannot read poses ({type(e).__name__}: {e})"
        poses = as_poses(position, yaw_raw)
        if isinstance(poses, str):
            return name, poses
        pos, yaw = poses
        n = len(pos)
        images = f["images/rgb_left"]
        if images.shape[:1] != (n,):
            return name, f"length mismatch: {images.shape[0] if images.shape else 0} " \
                         f"images but {n} poses"
        if n >= 2 and np.isfinite(pos).all():   # non-finite poses: validate() names them
            speed = implied_speed(pos, rate)
            lo, hi = speed_range
            if not lo <= speed <= hi:
                return name, (f"implied median speed {speed:.4g} m/s at rate_hz={rate:g} "
                              f"outside [{lo:g}, {hi:g}] m/s (wrong rate_hz, or a robot "
                              "that barely moves)")
        frames = []
        for i in range(n):
            try:
                frames.append(decode_image(_as_bytes(images[i]), image_size))
            except Exception as e:  # noqa: BLE001
                return name, f"cannot decode images/rgb_left[{i}] ({e})"
    try:
        stacked = stack_frames(frames)
    except ValueError as e:
        return name, str(e)
    return Trajectory(positions=pos, yaw=wrap(yaw), timestamps=np.arange(n) / rate,
                      frames=stacked, dataset=DATASET, spacing=spacing, name=name)


def iter_recon(src: str | os.PathLike, *, rate_hz: float,
               image_size: tuple[int, int] | None = None,
               speed_range: tuple[float, float] = (0.05, 3.0),
               table_path: str | os.PathLike | None = None) -> Iterator[Item]:
    """Yield a :class:`Trajectory` (or ``(name, reason)``) per ``*.hdf5`` file of ``src``
    (sorted), or for the single file ``src``. ``rate_hz`` is the (unstored) sampling rate,
    checked against ``speed_range``; spacing comes from the dataset table (``table_path``
    extends it). Names are ``"recon/<file stem>"``.

    Configuration errors (bad rate or range, missing ``src``) raise at call time."""
    info = dataset_info(DATASET, table_path)
    rate = check_rate(rate_hz)
    size = check_image_size(image_size)
    lo, hi = (float(v) for v in speed_range)
    if not 0 <= lo < hi:
        raise ValueError(f"speed_range must be (lo, hi) with 0 <= lo < hi, got {speed_range!r}")
    root = pathlib.Path(src)
    if root.is_file():
        files = [root]
    elif root.is_dir():
        files = sorted(p for p in root.glob("*.hdf5") if p.is_file())
    else:
        raise FileNotFoundError(f"{root}: no such RECON file or folder")

    def gen() -> Iterator[Item]:
        for path in files:
            name = f"{DATASET}/{path.stem}"
            try:
                yield _load(path, name, info.spacing, rate, size, (lo, hi))
            except Exception as e:  # noqa: BLE001 - never raise for one file
                yield name, f"{type(e).__name__}: {e}"

    return gen()
