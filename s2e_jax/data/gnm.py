"""GNM / ViNT / NoMaD processed folders -> :class:`Trajectory`.

The visualnav-transformer processing scripts write one folder per trajectory::

    <src>/<traj>/0.jpg ... <traj>/{T-1}.jpg
    <src>/<traj>/traj_data.pkl       # {"position": [T, 2] float, "yaw": [T] float}

No timestamps are stored: sample ``i`` is at ``i / rate_hz`` with the rate from the dataset
table (:mod:`s2e_jax.data.datasets`, 4 Hz by default) or the ``rate_hz`` argument. A folder
that cannot be read yields ``(name, reason)`` so that :func:`s2e_jax.data.shards.convert`
quarantines it; one bad trajectory never raises.
"""

from __future__ import annotations

import math
import os
import pathlib
import pickle
import re
from collections.abc import Iterator

import cv2
import numpy as np

from s2e_jax.data.datasets import dataset_info
from s2e_jax.data.record import Trajectory, wrap

Item = Trajectory | tuple[str, str]

_JPG = re.compile(r"^(\d+)\.jpg$")


def check_image_size(image_size) -> tuple[int, int] | None:
    if image_size is None:
        return None
    try:
        h, w = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (height, width), got {image_size!r}") from None
    if h <= 0 or w <= 0:
        raise ValueError(f"image_size must be positive, got {image_size!r}")
    return h, w


def check_rate(rate_hz) -> float:
    try:
        rate = float(rate_hz)
    except (TypeError, ValueError):
        raise ValueError(f"rate_hz must be a number, got {rate_hz!r}") from None
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate_hz must be positive and finite, got {rate_hz!r}")
    return rate


def decode_image(data: bytes | np.ndarray, image_size: tuple[int, int] | None) -> np.ndarray:
    """JPEG (or any cv2-readable) bytes -> RGB uint8 ``[H, W, 3]``, resized to ``image_size``
    (h, w) if given. Raises ValueError when the bytes do not decode."""
    buf = np.frombuffer(data, np.uint8) if isinstance(data, bytes | bytearray) \
        else np.ascontiguousarray(data).view(np.uint8).reshape(-1)
    if buf.size == 0:
        raise ValueError("empty image")
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError("not a decodable image")
    if image_size is not None and img.shape[:2] != image_size:
        img = cv2.resize(img, (image_size[1], image_size[0]), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img[..., ::-1])


def stack_frames(frames: list[np.ndarray]) -> np.ndarray:
    shapes = sorted({f.shape for f in frames})
    if len(shapes) > 1:
        raise ValueError(f"frames differ in size {shapes[:3]}; pass image_size")
    return np.stack(frames)


def as_poses(position, yaw) -> tuple[np.ndarray, np.ndarray] | str:
    """``position`` [T, >=2] -> [T, 2] float64 (x, y) and ``yaw`` [T] float64, or a reason."""
    try:
        pos = np.asarray(position, np.float64)
        yaw = np.asarray(yaw, np.float64)
    except (TypeError, ValueError) as e:
        return f"poses are not numeric arrays ({e})"
    if pos.ndim != 2 or pos.shape[1] < 2:
        return f"position must be [T, 2], got {list(pos.shape)}"
    if yaw.ndim == 2 and yaw.shape[1] == 1:
        yaw = yaw[:, 0]
    if yaw.ndim != 1:
        return f"yaw must be [T], got {list(yaw.shape)}"
    if len(yaw) != len(pos):
        return f"length mismatch: {len(pos)} positions but {len(yaw)} yaw values"
    return pos[:, :2].copy(), yaw


def _load(folder: pathlib.Path, name: str, dataset: str, spacing: float, rate: float,
          image_size: tuple[int, int] | None) -> Item:
    pkl = folder / "traj_data.pkl"
    if not pkl.is_file():
        return name, "missing traj_data.pkl"
    try:
        with open(pkl, "rb") as f:
            data = pickle.load(f)
    except Exception as e:  # noqa: BLE001 - any unpickling failure is a bad trajectory
        return name, f"unreadable traj_data.pkl ({type(e).__name__}: {e})"
    if not isinstance(data, dict) or not {"position", "yaw"} <= set(data):
        keys = sorted(map(str, data)) if isinstance(data, dict) else type(data).__name__
        return name, f"traj_data.pkl must hold 'position' and 'yaw', got {keys}"
    poses = as_poses(data["position"], data["yaw"])
    if isinstance(poses, str):
        return name, f"traj_data.pkl: {poses}"
    pos, yaw = poses
    n = len(pos)
    found = sorted(int(m.group(1)) for p in folder.iterdir() if (m := _JPG.match(p.name)))
    if found != list(range(n)):
        missing = sorted(set(range(n)) - set(found))
        detail = f"; missing {', '.join(f'{i}.jpg' for i in missing[:5])}" if missing else ""
        return name, f"length mismatch: {len(found)} images but {n} poses{detail}"
    frames = []
    for i in range(n):
        path = folder / f"{i}.jpg"
        try:
            frames.append(decode_image(path.read_bytes(), image_size))
        except Exception as e:  # noqa: BLE001 - cv2 / OS errors name the file
            return name, f"cannot decode {i}.jpg ({e})"
    try:
        stacked = stack_frames(frames)
    except ValueError as e:
        return name, str(e)
    return Trajectory(positions=pos, yaw=wrap(yaw), timestamps=np.arange(n) / rate,
                      frames=stacked, dataset=dataset, spacing=spacing, name=name)


def is_traj_folder(path: str | os.PathLike) -> bool:
    """True when ``path`` is one trajectory folder (it holds ``traj_data.pkl``)."""
    return (pathlib.Path(path) / "traj_data.pkl").is_file()


def load_gnm(folder: str | os.PathLike, dataset: str, *, rate_hz: float | None = None,
             table_path: str | os.PathLike | None = None,
             image_size: tuple[int, int] | None = None) -> Item:
    """One trajectory folder -> :class:`Trajectory` or ``(name, reason)``, as :func:`iter_gnm`
    reads each of its folders (same arguments)."""
    info = dataset_info(dataset, table_path)
    rate = check_rate(info.rate_hz if rate_hz is None else rate_hz)
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: not a GNM trajectory folder")
    name = f"{dataset}/{folder.name}"
    try:
        return _load(folder, name, dataset, info.spacing, rate, check_image_size(image_size))
    except Exception as e:  # noqa: BLE001 - never raise for one trajectory
        return name, f"{type(e).__name__}: {e}"


def iter_gnm(src: str | os.PathLike, dataset: str, *, rate_hz: float | None = None,
             table_path: str | os.PathLike | None = None,
             image_size: tuple[int, int] | None = None) -> Iterator[Item]:
    """Yield a :class:`Trajectory` (or ``(name, reason)``) per trajectory folder of ``src``,
    sorted by folder name. ``dataset`` picks the spacing and default rate from the table
    (``table_path`` extends it); ``rate_hz`` overrides the rate; ``image_size`` (h, w)
    resizes every frame. Trajectory names are ``"<dataset>/<folder>"``.

    Configuration errors (unknown dataset, bad rate, missing ``src``) raise at call time."""
    info = dataset_info(dataset, table_path)
    rate = check_rate(info.rate_hz if rate_hz is None else rate_hz)
    size = check_image_size(image_size)
    root = pathlib.Path(src)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a folder of GNM trajectory folders")
    folders = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))

    def gen() -> Iterator[Item]:
        for folder in folders:
            name = f"{dataset}/{folder.name}"
            try:
                yield _load(folder, name, dataset, info.spacing, rate, size)
            except Exception as e:  # noqa: BLE001 - never raise for one trajectory
                yield name, f"{type(e).__name__}: {e}"

    return gen()
