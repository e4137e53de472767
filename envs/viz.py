"""Top-down plots (matplotlib) and rollout videos (camera | top-down, imageio/ffmpeg)."""

from __future__ import annotations

import pathlib

import cv2
import numpy as np

from envs.scene import PED_RADIUS, PIT


def _np(layout):
    import jax

    return jax.tree.map(np.asarray, layout)


def _window(lay, xy: np.ndarray, margin: float = 6.0):
    pts = np.concatenate([lay.path, xy.reshape(-1, 2)])
    x0, x1 = pts[:, 0].min() - margin, pts[:, 0].max() + margin
    y_lim = max(lay.facade_y.max() + 1.0, 6.0)
    return x0, x1, -y_lim, y_lim


def topdown_png(path: str | pathlib.Path, layout, robot_xy: np.ndarray,
                ped_xy: np.ndarray | None = None, title: str = "") -> pathlib.Path:
    """One episode from above: street, obstacles, reference path, robot and pedestrians.

    ``robot_xy [T, 2]``, ``ped_xy [T, NP, 2]``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patches as mp
    import matplotlib.pyplot as plt

    lay = _np(layout)
    x0, x1, y0, y1 = _window(lay, robot_xy)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    pal = lay.palette
    ax.add_patch(mp.Rectangle((x0, y0), x1 - x0, y1 - y0, color=pal.grass))
    ax.add_patch(mp.Rectangle((x0, -lay.road_half), x1 - x0, 2 * lay.road_half, color=pal.road))
    for side, sgn in ((0, 1), (1, -1)):
        lo, hi, fy = lay.walk_lo[side], lay.walk_hi[side], lay.facade_y[side]
        ax.add_patch(mp.Rectangle((x0, min(sgn * lo, sgn * hi)), x1 - x0, hi - lo,
                                  color=pal.sidewalk))
        ax.add_patch(mp.Rectangle((x0, min(sgn * fy, sgn * (fy + 3))), x1 - x0, 3,
                                  color=pal.facade[side]))
        for px, on in zip(lay.pit_x[side], lay.pit_on[side], strict=True):
            if on:
                yy = sgn * lo if sgn > 0 else -(lo + PIT)
                ax.add_patch(mp.Rectangle((px - PIT / 2, yy), PIT, PIT, color=pal.soil))
    ax.add_patch(mp.Rectangle((lay.cross_x - lay.cross_half, -lay.walk_lo.max()),
                              2 * lay.cross_half, 2 * lay.walk_lo.max(), color=pal.marking,
                              alpha=0.5))
    for p, h, yaw, rgb, on in zip(lay.box_pos, lay.box_half, lay.box_yaw, lay.box_rgb,
                                  lay.box_on, strict=True):
        if on:
            c, s = np.cos(yaw), np.sin(yaw)
            corner = p - np.array([c * h[0] - s * h[1], s * h[0] + c * h[1]])
            ax.add_patch(mp.Rectangle(corner, 2 * h[0], 2 * h[1], angle=np.degrees(yaw),
                                      color=rgb, ec="k", lw=0.5))
    for p, r, rgb, on in zip(lay.round_pos, lay.round_radius, lay.round_rgb, lay.round_on,
                             strict=True):
        if on:
            ax.add_patch(mp.Circle(p, r, color=rgb, ec="k", lw=0.5))
    ax.plot(lay.path[:, 0], lay.path[:, 1], "--", color="royalblue", lw=1.2, label="reference")
    if ped_xy is not None:
        for j in range(ped_xy.shape[1]):
            if lay.ped_on[j]:
                ax.plot(ped_xy[:, j, 0], ped_xy[:, j, 1], color=lay.ped_rgb[j], lw=1, alpha=0.7)
                ax.add_patch(mp.Circle(ped_xy[-1, j], PED_RADIUS, color=lay.ped_rgb[j]))
    ax.plot(robot_xy[:, 0], robot_xy[:, 1], color="crimson", lw=2, label="robot")
    ax.plot(*lay.start, "o", color="limegreen", ms=8, label="start")
    ax.plot(*lay.goal, "*", color="gold", ms=14, mec="k", label="goal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title, fontsize=9)
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _topdown_frame(lay, robot_xy, robot_yaw, ped_xy, size=(256, 512)) -> np.ndarray:
    """A cheap raster top-down view for videos (cv2), robot-centred."""
    h, w = size
    scale = 14.0                                  # pixels per metre
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = (lay.palette.grass * 255).astype(np.uint8)

    def px(p):
        return (int(w / 2 + (p[0] - robot_xy[0]) * scale), int(h / 2 - p[1] * scale))

    def band(ylo, yhi, rgb):
        cv2.rectangle(img, (0, px((0, yhi))[1]), (w, px((0, ylo))[1]),
                      tuple(int(c * 255) for c in rgb), -1)

    band(-lay.road_half, lay.road_half, lay.palette.road)
    for side, sgn in ((0, 1), (1, -1)):
        lo, hi = lay.walk_lo[side], lay.walk_hi[side]
        band(min(sgn * lo, sgn * hi), max(sgn * lo, sgn * hi), lay.palette.sidewalk)
    for p, h_, on in zip(lay.box_pos, lay.box_half, lay.box_on, strict=True):
        if on:
            cv2.rectangle(img, px(p - h_[:2]), px(p + h_[:2]), (60, 60, 60), -1)
    for p, r, on in zip(lay.round_pos, lay.round_radius, lay.round_on, strict=True):
        if on:
            cv2.circle(img, px(p), max(int(r * scale), 2), (40, 40, 40), -1)
    pts = np.array([px(p) for p in lay.path], np.int32)
    cv2.polylines(img, [pts], False, (65, 105, 225), 1)
    for j in range(ped_xy.shape[0]):
        if lay.ped_on[j]:
            cv2.circle(img, px(ped_xy[j]), int(PED_RADIUS * scale),
                       tuple(int(c * 255) for c in lay.ped_rgb[j]), -1)
    cv2.drawMarker(img, px(lay.goal), (255, 215, 0), cv2.MARKER_STAR, 14, 2)
    c = px(robot_xy)
    tip = (int(c[0] + 10 * np.cos(robot_yaw)), int(c[1] - 10 * np.sin(robot_yaw)))
    cv2.circle(img, c, int(0.4 * scale), (220, 20, 60), -1)
    cv2.line(img, c, tip, (255, 255, 255), 2)
    return img


def rollout_video(path: str | pathlib.Path, layout, frames: np.ndarray, robot_xy: np.ndarray,
                  robot_yaw: np.ndarray, ped_xy: np.ndarray, fps: int = 5) -> pathlib.Path:
    """mp4 of one episode: the robot's camera (left) beside a top-down view (right).

    ``frames [T, H, W, 3] uint8``, ``robot_xy [T, 2]``, ``robot_yaw [T]``, ``ped_xy [T, NP, 2]``.
    """
    import imageio.v2 as imageio

    lay = _np(layout)
    out = []
    for t in range(frames.shape[0]):
        cam = cv2.resize(frames[t], (256, 256), interpolation=cv2.INTER_NEAREST)
        top = _topdown_frame(lay, robot_xy[t], robot_yaw[t], ped_xy[t])
        out.append(np.concatenate([cam, top], 1))
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimwrite(path, out, fps=fps, macro_block_size=1)
    return path
