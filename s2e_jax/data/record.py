"""The canonical trajectory record, its validation and 5 Hz resampling.

Every source (GNM folders, RECON HDF5, simulator rollouts) converts to :class:`Trajectory`:
poses in a world frame, timestamps, one RGB frame per step, the dataset id and its metric
waypoint spacing. Invalid trajectories are quarantined with a reason, never silently fixed.
"""

from __future__ import annotations

import dataclasses

import numpy as np

RATE_HZ = 5.0


@dataclasses.dataclass
class Trajectory:
    """One trajectory. Shapes: positions [T, 2] (m), yaw [T] (rad, wrapped to [-pi, pi]),
    timestamps [T] (s, strictly increasing), frames [T, H, W, 3] uint8."""

    positions: np.ndarray
    yaw: np.ndarray
    timestamps: np.ndarray
    frames: np.ndarray
    dataset: str
    spacing: float            # metric waypoint spacing of the dataset (m per normalised unit)
    name: str = ""            # source id, for rejects and inspection

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def duration(self) -> float:
        return float(self.timestamps[-1] - self.timestamps[0]) if len(self) else 0.0


def wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def validate(t: Trajectory, min_steps: int = 2) -> str | None:
    """The reason ``t`` is invalid, or None."""
    n = t.positions.shape[0] if t.positions.ndim else 0
    if t.positions.ndim != 2 or t.positions.shape[-1] != 2:
        return f"positions must be [T, 2], got {list(t.positions.shape)}"
    for name, arr in (("yaw", t.yaw), ("timestamps", t.timestamps)):
        if arr.shape != (n,):
            return f"{name} must be [{n}], got {list(arr.shape)}"
    if t.frames.ndim != 4 or t.frames.shape[0] != n or t.frames.shape[-1] != 3:
        return f"frames must be [{n}, H, W, 3], got {list(t.frames.shape)}"
    if t.frames.dtype != np.uint8:
        return f"frames must be uint8, got {t.frames.dtype}"
    if n < min_steps:
        return f"too short: {n} steps (< {min_steps})"
    for name, arr in (("positions", t.positions), ("yaw", t.yaw), ("timestamps", t.timestamps)):
        if not np.isfinite(arr).all():
            return f"non-finite values in {name}"
    if (np.diff(t.timestamps) <= 0).any():
        return "timestamps not strictly increasing"
    if (np.abs(t.yaw) > np.pi + 1e-6).any():
        return "yaw not wrapped to [-pi, pi]"
    if not (np.isfinite(t.spacing) and t.spacing > 0):
        return f"bad waypoint spacing {t.spacing!r}"
    return None


def resample(t: Trajectory, rate_hz: float = RATE_HZ) -> Trajectory:
    """Resample to ``rate_hz``: poses interpolated (yaw unwrapped), frames nearest in time."""
    # relative time: epoch-scale timestamps would lose the last sample to rounding
    rel = t.timestamps - t.timestamps[0]
    n = int(np.floor(rel[-1] * rate_hz + 1e-6)) + 1
    rs = np.arange(n) / rate_hz
    ts = t.timestamps[0] + rs
    pos = np.stack([np.interp(rs, rel, t.positions[:, i]) for i in range(2)], -1)
    yaw = wrap(np.interp(rs, rel, np.unwrap(t.yaw)))
    idx = np.clip(np.searchsorted(rel, rs), 0, len(t) - 1)
    prev = np.clip(idx - 1, 0, len(t) - 1)
    nearer = np.abs(rel[prev] - rs) <= np.abs(rel[idx] - rs)
    idx = np.where(nearer, prev, idx)
    return dataclasses.replace(t, positions=pos, yaw=yaw, timestamps=ts, frames=t.frames[idx])


def to_robot_frame(xy: np.ndarray, origin: np.ndarray, yaw: float) -> np.ndarray:
    """World points ``[..., 2]`` in the frame of a robot at ``origin`` heading ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(xy) - origin
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def from_robot_frame(local: np.ndarray, origin: np.ndarray, yaw: float) -> np.ndarray:
    """Inverse of :func:`to_robot_frame`: robot-frame points ``[..., 2]`` to the world."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = np.asarray(local)[..., 0], np.asarray(local)[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], -1) + origin
