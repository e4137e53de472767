"""``s2e replay --policy FILE SRC``: an exported policy open loop on recorded GNM footage.

SRC is one GNM trajectory folder (``<traj>/<i>.jpg`` + ``traj_data.pkl``) or a folder of
them (read by :mod:`s2e_jax.data.gnm`, resampled to the policy's 5 Hz step as ``s2e convert``
does). For every 5 Hz frame ``t`` with a recorded future the policy (:class:`s2e_jax.deploy.
Policy`, any export) sees the frame (resized to its image_size, with its own frame history)
and the goal point: the recorded pose ``goal_steps`` ahead in the robot frame at ``t``. Its
modes are scored against the recorded path (the next ``horizon`` poses, robot frame, metres)
with the pretraining metrics (:mod:`s2e_jax.losses`):

* ``min_ade_m`` / ``min_fde_m``: minADE / minFDE over the ``top_k`` most likely modes;
* ``ade_top1_m``: ADE of the highest-weight mode (what the robot would follow);
* ``map``: mAP of the modes' end points (thresholds 0.5 / 1 / 2 x the dataset's spacing).

Outputs in the run folder: ``<traj>/replay.mp4`` (each frame upscaled ``scale`` x, every mode
drawn on the ground plane with its weight as opacity, the recorded path in green, the goal as
a cyan dot, a top-down inset), ``<traj>/predictions.npz`` and ``metrics.json`` (per trajectory
and overall; trajectories that cannot be read or are too short are listed as rejected).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Literal

import cv2
import numpy as np

from s2e_jax import losses
from s2e_jax.config import ConfigError
from s2e_jax.data.gnm import is_traj_folder, iter_gnm, load_gnm
from s2e_jax.data.record import RATE_HZ, resample, to_robot_frame, validate
from s2e_jax.deploy import Policy
from s2e_jax.run import Run, progress

MODE_RGB = (255, 140, 0)      # predicted modes
PATH_RGB = (0, 230, 0)        # recorded future path
GOAL_RGB = (0, 220, 255)      # goal point


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
    name: str = "replay"
    out_dir: str = "runs"
    policy: str = ""                   # an export: policy.msgpack, *.stablehlo or *.onnx
    src: str = ""                      # a GNM trajectory folder or a folder of them
    dataset: str = "recon"             # the dataset's name in the spacing / rate table
    rate_hz: float | None = None       # source rate; None: the table's value
    table: str = ""                    # optional JSON extending the dataset table
    goal_steps: int = 0                # goal = recorded pose this many 5 Hz steps ahead; 0: horizon
    goal: Literal["point", "image", "both", "none"] = "point"   # what the policy is given
    top_k: int = 6                     # minADE / minFDE over the k most likely modes
    video: bool = True
    scale: int = 4                     # video frames: the source frame upscaled this much
    fps: float = RATE_HZ
    camera_height_m: float = 0.5       # ground-plane projection of the paths into the frame
    camera_pitch_deg: float = 10.0     # downwards
    fov_deg: float = 90.0              # horizontal
    inset: bool = True                 # top-down inset (bottom right)
    inset_range_m: float = 0.0         # metres the inset spans ahead; 0: fit the paths


def presets() -> dict[str, ReplayConfig]:
    return {"default": ReplayConfig(), "tiny": ReplayConfig(scale=2, inset=False)}


# ----------------------------------------------------------------------------- geometry
def future_in_robot_frame(positions: np.ndarray, yaw: np.ndarray, horizon: int,
                          goal_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Recorded futures of a 5 Hz trajectory ``positions [N, 2]``, ``yaw [N]``, for each frame
    ``t < N - max(horizon, goal_steps)``: the path ``[N', horizon, 2]`` (poses ``t+1 ..
    t+horizon``) and the goal ``[N', 2]`` (pose ``t+goal_steps``), both in the robot frame at
    ``t`` (x forward, y left, metres)."""
    n = len(positions) - max(horizon, goal_steps)
    if n <= 0:
        z = np.zeros((0, horizon, 2)), np.zeros((0, 2))
        return z
    paths = np.stack([to_robot_frame(positions[t + 1:t + 1 + horizon], positions[t], yaw[t])
                      for t in range(n)])
    goals = np.stack([to_robot_frame(positions[t + goal_steps], positions[t], yaw[t])
                      for t in range(n)])
    return paths, goals


def project_ground(points: np.ndarray, image_hw: tuple[int, int], height_m: float,
                   pitch_deg: float, fov_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Ground points ``[..., 2]`` (robot frame, z = 0) -> pixels ``[..., 2]`` (u, v) of a
    pinhole camera ``height_m`` above the robot's origin, pitched down ``pitch_deg``, with
    horizontal field of view ``fov_deg``; and ``valid [...]`` (in front of the camera)."""
    h, w = image_hw
    f = 0.5 * w / math.tan(math.radians(fov_deg) / 2)
    p = math.radians(pitch_deg)
    x, y = np.asarray(points, np.float64)[..., 0], np.asarray(points, np.float64)[..., 1]
    z_c = x * math.cos(p) + height_m * math.sin(p)           # depth along the optical axis
    down = -x * math.sin(p) + height_m * math.cos(p)
    valid = z_c > 1e-2
    zs = np.where(valid, z_c, 1.0)
    uv = np.stack([0.5 * w - f * y / zs, 0.5 * h + f * down / zs], -1)
    return np.clip(uv, -1e4, 1e4), valid


# ----------------------------------------------------------------------------- metrics
def path_metrics(waypoints: np.ndarray, weights: np.ndarray, path: np.ndarray, spacing: float,
                 top_k: int = 6) -> dict[str, np.ndarray | float]:
    """``waypoints [N, M, T, 2]``, ``weights [N, M]``, recorded ``path [N, T, 2]`` (metres) ->
    per-frame ``min_ade_m``, ``min_fde_m``, ``ade_top1_m`` ``[N]`` and the pooled ``map``
    (:func:`s2e_jax.losses.mean_average_precision` in units of ``spacing``)."""
    import jax.numpy as jp

    ade, fde = losses.min_ade_fde(jp.asarray(waypoints), jp.asarray(weights), jp.asarray(path),
                                  k=top_k)
    best = np.argmax(weights, -1)
    top1 = waypoints[np.arange(len(best)), best]                       # [N, T, 2]
    ade_top1 = np.linalg.norm(top1 - path, axis=-1).mean(-1)
    m_ap = losses.mean_average_precision(waypoints / spacing, weights, path / spacing)
    return {"min_ade_m": np.asarray(ade, np.float64), "min_fde_m": np.asarray(fde, np.float64),
            "ade_top1_m": ade_top1, "map": float(m_ap)}


def pooled_map(pooled: list[tuple[dict, dict, float]]) -> float:
    """mAP over the frames of several trajectories: ``(outputs, metrics, spacing)`` each."""
    norm = [(o["waypoints"] / sp, o["mode_weights"], o["path"] / sp) for o, _, sp in pooled]
    return losses.mean_average_precision(*(np.concatenate(x) for x in zip(*norm, strict=True)))


def summarize(per_frame: dict, frames: int) -> dict[str, float]:
    return {"frames": frames, **{k: float(np.mean(v)) for k, v in per_frame.items()
                                 if k != "map"}, "map": per_frame["map"]}


# ----------------------------------------------------------------------------- drawing
def _polyline(img, pts_uv, valid, rgb, alpha: float, thickness: int) -> np.ndarray:
    overlay = img.copy()
    seg = []
    for uv, ok in zip(pts_uv, valid, strict=True):
        if ok:
            seg.append(uv)
        elif seg:
            break
    if len(seg) >= 2:
        cv2.polylines(overlay, [np.round(np.asarray(seg)).astype(np.int32)], False, rgb,
                      thickness, cv2.LINE_AA)
    for uv in seg[1:]:
        cv2.circle(overlay, tuple(int(v) for v in np.round(uv)), thickness + 1, rgb, -1)
    return cv2.addWeighted(overlay, alpha, img, 1 - alpha, 0)


def _inset(waypoints, weights, path, goal, size: int, range_m: float) -> np.ndarray:
    """Top-down view ``[size, size, 3]``: robot at the bottom centre, x up, y left."""
    img = np.full((size, size, 3), 30, np.uint8)
    span = range_m or max(1.0, float(np.abs(np.concatenate(
        [waypoints.reshape(-1, 2), path, goal[None]])).max()) * 1.1)
    k = (size - 8) / span

    def px(p):
        p = np.asarray(p)
        return np.stack([size / 2 - k * p[..., 1], size - 4 - k * p[..., 0]], -1)

    ok = np.ones(path.shape[0] + 1, bool)
    for m in np.argsort(weights):
        a = float(weights[m] / max(weights.max(), 1e-9))
        img = _polyline(img, px(np.concatenate([[[0, 0]], waypoints[m]])), ok, MODE_RGB,
                        0.15 + 0.85 * a, 1)
    img = _polyline(img, px(np.concatenate([[[0, 0]], path])), ok, PATH_RGB, 1.0, 1)
    cv2.circle(img, tuple(int(v) for v in px(goal)), 3, GOAL_RGB, -1)
    cv2.circle(img, (size // 2, size - 4), 3, (255, 255, 255), -1)
    return img


def draw_frame(frame: np.ndarray, waypoints: np.ndarray, weights: np.ndarray,
               path: np.ndarray, goal: np.ndarray, cfg: ReplayConfig) -> np.ndarray:
    """One video frame: ``frame [H, W, 3]`` upscaled ``cfg.scale`` x with the modes
    ``waypoints [M, T, 2]`` (opacity = weight / max weight), the recorded ``path [T, 2]`` and the
    ``goal [2]`` projected on the ground plane -> uint8 ``[s*H, s*W, 3]``."""
    s = max(int(cfg.scale), 1)
    h, w = frame.shape[:2]
    img = cv2.resize(frame, (w * s, h * s), interpolation=cv2.INTER_CUBIC)
    cam = (cfg.camera_height_m, cfg.camera_pitch_deg, cfg.fov_deg)
    origin = np.zeros((1, 2))
    thick = max(1, s // 2)
    for m in np.argsort(weights):                       # most likely drawn last (on top)
        uv, ok = project_ground(np.concatenate([origin, waypoints[m]]), (h * s, w * s), *cam)
        a = float(weights[m] / max(weights.max(), 1e-9))
        img = _polyline(img, uv, ok, MODE_RGB, 0.15 + 0.85 * a, thick)
    uv, ok = project_ground(np.concatenate([origin, path]), (h * s, w * s), *cam)
    img = _polyline(img, uv, ok, PATH_RGB, 1.0, thick)
    guv, gok = project_ground(goal, (h * s, w * s), *cam)
    if gok:
        cv2.circle(img, tuple(int(v) for v in guv), 2 * thick + 1, GOAL_RGB, -1)
    if cfg.inset:
        n = max(32, min(h * s, w * s) // 3)
        img[-n:, -n:] = _inset(waypoints, weights, path, goal, n, cfg.inset_range_m)
    return img


# ----------------------------------------------------------------------------- job
def _trajectories(cfg: ReplayConfig):
    src = pathlib.Path(cfg.src)
    if not src.exists():
        raise FileNotFoundError(f"src {src}: no such folder")
    kw = dict(rate_hz=cfg.rate_hz, table_path=cfg.table or None)
    if is_traj_folder(src):
        return [load_gnm(src, cfg.dataset, **kw)]
    if src.is_dir() and not any(p.is_dir() and not p.name.startswith(".") for p in src.iterdir()):
        raise ValueError(f"src {src}: no GNM trajectory folders in it (expected "
                         f"<traj>/<i>.jpg + traj_data.pkl)")
    return iter_gnm(src, cfg.dataset, **kw)


def replay_trajectory(policy, traj, cfg: ReplayConfig, goal_steps: int):
    """Run ``policy`` over one 5 Hz :class:`Trajectory` -> dict of ``frames [N', H, W, 3]``,
    ``waypoints [N', M, T, 2]``, ``mode_weights [N', M]``, ``path [N', T, 2]``,
    ``goal [N', 2]`` (N' frames with a recorded future)."""
    paths, goals = future_in_robot_frame(traj.positions, traj.yaw, policy.horizon, goal_steps)
    s = policy.image_size
    small = np.stack([cv2.resize(f, (s, s), interpolation=cv2.INTER_AREA)
                      for f in traj.frames]) if len(traj) else traj.frames
    wps, wts = [], []
    policy.reset()
    for t in range(len(paths)):
        gp = goals[t] if cfg.goal in ("point", "both") else None
        gi = small[t + goal_steps] if cfg.goal in ("image", "both") else None
        policy.act(small[t], gp, gi)
        wps.append(np.asarray(policy.last["waypoints"][0], np.float64))
        wts.append(np.asarray(policy.last["mode_weights"][0], np.float64))
    return {"frames": traj.frames[:len(paths)], "waypoints": np.stack(wps),
            "mode_weights": np.stack(wts), "path": paths, "goal": goals}


def write_video(path: pathlib.Path, out: dict, cfg: ReplayConfig) -> pathlib.Path:
    import imageio.v2 as imageio

    frames = [draw_frame(f, w, m, p, g, cfg) for f, w, m, p, g in
              zip(out["frames"], out["waypoints"], out["mode_weights"], out["path"],
                  out["goal"], strict=True)]
    frames = [f[:f.shape[0] // 2 * 2, :f.shape[1] // 2 * 2] for f in frames]   # yuv420p: even
    imageio.mimwrite(path, frames, fps=cfg.fps, macro_block_size=1)
    return path


def run(cfg: ReplayConfig) -> dict:
    """``s2e replay``: metrics.json, per-trajectory replay.mp4 and predictions.npz."""
    if not cfg.policy or not cfg.src:
        raise ConfigError("replay needs --policy FILE and SRC (a GNM trajectory folder)")
    if not pathlib.Path(cfg.policy).exists():
        raise FileNotFoundError(f"policy {cfg.policy}: no such file")
    if cfg.goal_steps < 0 or cfg.top_k < 1:
        raise ConfigError(f"goal_steps must be >= 0 and top_k >= 1, got {cfg.goal_steps}, "
                          f"{cfg.top_k}")
    items = _trajectories(cfg)
    policy = Policy.load(cfg.policy)
    goal_steps = cfg.goal_steps or policy.horizon
    need = max(policy.horizon, goal_steps) + 1
    per_traj, rejected, pooled = {}, [], []
    seen = 0
    with Run(cfg.out_dir, cfg.name, cfg, tensorboard=False) as run_:
        for item in progress(items, desc="replay"):
            seen += 1
            if isinstance(item, tuple):
                rejected.append({"name": item[0], "reason": item[1]})
                continue
            reason = validate(item)
            traj = resample(item) if reason is None else item
            if reason is None and len(traj) < need:
                reason = (f"too short: {len(traj)} steps at {RATE_HZ:g} Hz, needs {need} "
                          f"(horizon {policy.horizon}, goal_steps {goal_steps})")
            if reason is not None:
                rejected.append({"name": item.name, "reason": reason})
                continue
            out = replay_trajectory(policy, traj, cfg, goal_steps)
            m = path_metrics(out["waypoints"], out["mode_weights"], out["path"], traj.spacing,
                             cfg.top_k)
            folder = item.name.split("/", 1)[-1]
            np.savez_compressed(run_.path(folder, "predictions.npz"),
                                **{k: v for k, v in out.items() if k != "frames"})
            row = summarize(m, len(out["path"]))
            if cfg.video:
                row["video"] = str(write_video(run_.path(folder, "replay.mp4"), out, cfg)
                                   .relative_to(run_.dir))
            per_traj[item.name] = row
            pooled.append((out, m, traj.spacing))
        if seen == 0:
            raise ValueError(f"src {cfg.src}: no GNM trajectory folders in it (expected "
                             f"<traj>/<i>.jpg + traj_data.pkl)")
        if not pooled:
            raise ValueError(f"src {cfg.src}: no usable trajectory ({len(rejected)} rejected; "
                             f"{rejected[0]['name']}: {rejected[0]['reason']})")
        cat = {k: np.concatenate([p[1][k] for p in pooled]) for k in pooled[0][1] if k != "map"}
        cat["map"] = pooled_map(pooled)
        overall = summarize(cat, sum(r["frames"] for r in per_traj.values()))
        overall["trajectories"] = len(per_traj)
        result = {"policy": str(cfg.policy), "src": str(cfg.src), "horizon": policy.horizon,
                  "goal_steps": goal_steps, "goal": cfg.goal, "top_k": cfg.top_k,
                  "overall": overall, "trajectories": per_traj, "rejected": rejected,
                  "run": str(run_.dir)}
        run_.log(0, {f"replay/{k}": v for k, v in overall.items()})
        run_.path("metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"replay: {overall['trajectories']} trajectories, {overall['frames']} frames, "
          f"{len(rejected)} rejected: minADE {overall['min_ade_m']:.3f} m, minFDE "
          f"{overall['min_fde_m']:.3f} m, top-1 ADE {overall['ade_top1_m']:.3f} m, mAP "
          f"{overall['map']:.3f} -> {run_.dir}")
    return result
