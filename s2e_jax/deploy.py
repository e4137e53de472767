"""Run an exported policy on a robot: numpy in, numpy out, no simulator.

``Policy.load(path)`` reads any export of ``s2e export``: ``policy.msgpack`` (flax parameters;
needs flax and this package's models), ``*.stablehlo`` (a serialised ``jax.export.Exported``;
needs jax only) or ``*.onnx`` (needs onnxruntime only). ``policy.act(frame, goal_point_m,
goal_image=None) -> waypoints [T, 2]`` (metres, robot frame: x forward, y left) keeps the
policy's k-frame history itself: call it once per decision at the policy's rate (5 Hz, the
frames the model was trained on are 0.2 s apart); the first call (or the first after
``reset()``) fills the history with that frame, as the simulator's reset does. A
feature-cached artefact (``s2e export ... cache=features``, ``policy-cached.*``) runs the CNN
once per call, on the current frame only: ``Policy`` then keeps the last k frames' pooled
features ``[k, C]`` (the artefact's ``frame_feature`` output) instead of the frames, and the
goal image's feature map ``[h, w, C]`` (``frame_map`` of one extra call with the goal image as
``frame``, made when the goal image differs by value from the last one or is the first after
a reset; no goal image: zeros). Its first call after a reset runs the program once more for
the frame's feature, which fills the history; so it acts exactly as the frame history does.
``controller(waypoints, robot)`` turns waypoints into a (v, w) command with the simulator's
rule (``envs.sidewalk.pd_control``) and the robot's limits (``envs/robots``). This module
imports neither mujoco nor ``envs``.
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from s2e_jax.models.config import GoalMode  # no jax: a plain enum

INPUTS = ("frames", "goal_point", "goal_image", "goal_mode")
OUTPUTS = ("waypoints", "mode_weights", "velocity_scale")
# cache=features (models.inference.make_cached_export_fn; same names, without jax)
CACHED_INPUTS = ("frame", "past_features", "goal_point", "goal_map", "goal_mode")
CACHED_OUTPUTS = OUTPUTS + ("frame_feature", "frame_map")
CACHES = ("none", "features")


def io_names(cache: str = "none") -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(inputs, outputs)`` of an artefact with ``cache`` none | features."""
    if cache not in CACHES:
        raise ValueError(f"cache must be none or features, got {cache!r}")
    return (INPUTS, OUTPUTS) if cache == "none" else (CACHED_INPUTS, CACHED_OUTPUTS)


def meta_io_names(meta: dict) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(inputs, outputs)`` of an artefact from its metadata's io table (an older
    ``cache=features`` artefact took ``goal_image``), else ``io_names`` of its cache."""
    if "inputs" in meta and "outputs" in meta:
        return tuple(r["name"] for r in meta["inputs"]), tuple(r["name"] for r in meta["outputs"])
    return io_names(meta.get("cache", "none"))

# (v_max m/s, w_max rad/s) of envs/robots (WheeledRobot, QuadrupedRobot, HumanoidRobot);
# tests/test_deploy.py checks them against the robot classes
ROBOT_LIMITS = {"wheeled": (1.5, 1.5), "quadruped": (1.2, 1.5), "humanoid": (1.0, 1.0)}
CONTROL_DT = 0.2        # one decision, 5 Hz (envs.config.EnvConfig.control_dt)
PD_INDEX = 1            # the waypoint the controller tracks (EnvConfig.pd_index)


def artefact_format(path: str | pathlib.Path) -> str:
    """``msgpack`` | ``stablehlo`` | ``onnx`` from the file name (a folder: its policy.msgpack)."""
    p = pathlib.Path(path)
    if p.is_dir() or p.suffix == ".msgpack":
        return "msgpack"
    if p.suffix in (".stablehlo", ".onnx"):
        return p.suffix[1:]
    raise ValueError(f"policy {path}: unknown format (expected .msgpack, .stablehlo or .onnx)")


def metadata_path(artefact: str | pathlib.Path) -> pathlib.Path:
    p = pathlib.Path(artefact)
    return p.with_name(p.name + ".json")


def inputs_path(artefact: str | pathlib.Path) -> pathlib.Path:
    p = pathlib.Path(artefact)
    return p.with_name(p.name + ".inputs.npz")


# ----------------------------------------------------------------------------- runners
class StableHLORunner:
    """A serialised ``jax.export.Exported`` (jax only): ``runner(*inputs) -> {output: array}``
    in the order of ``io_names(cache)`` (or ``names``: ``(inputs, outputs)``)."""

    def __init__(self, blob: bytes, cache: str = "none", names=None):
        import jax

        self.inputs, self.outputs = names or io_names(cache)
        self.exported = jax.export.deserialize(bytearray(blob))
        self._call = jax.jit(self.exported.call)

    def __call__(self, *args) -> dict:
        out = self._call(*args)
        return {k: np.asarray(v) for k, v in zip(self.outputs, out, strict=True)}


class OnnxRunner:
    """An ONNX model (onnxruntime, CPU): ``runner(*inputs) -> {output: array}``."""

    def __init__(self, blob: bytes, threads: int = 0, cache: str = "none", names=None):
        import onnxruntime as ort

        self.inputs, self.outputs = names or io_names(cache)
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        self.session = ort.InferenceSession(blob, opts, providers=["CPUExecutionProvider"])

    def __call__(self, *args) -> dict:
        feed = dict(zip(self.inputs, args, strict=True))
        out = self.session.run(list(self.outputs), feed)
        return {k: np.asarray(v) for k, v in zip(self.outputs, out, strict=True)}


class FlaxRunner:
    """The flax policy itself (``models.inference.make_export_fn``), jitted."""

    def __init__(self, params, anchors, model_cfg, kind: str = "bc", spacing: float = 0.25):
        import jax

        from s2e_jax.models.inference import make_export_fn

        self._call = jax.jit(make_export_fn(model_cfg, params, anchors, kind=kind,
                                            spacing=spacing))

    @classmethod
    def load(cls, path) -> tuple[FlaxRunner, dict]:
        from s2e_jax.config import to_dict
        from s2e_jax.restore import load_any

        params, anchors, model, header = load_any(path)
        runner = cls(params, anchors, model, header.get("kind", "bc"), header["spacing"])
        return runner, dict(header, model=to_dict(model))

    def __call__(self, frames, goal_point, goal_image, goal_mode) -> dict:
        out = self._call(frames, goal_point, goal_image, goal_mode)
        return {k: np.asarray(v) for k, v in zip(OUTPUTS, out, strict=True)}


def load_runner(path: str | pathlib.Path):
    """``(runner, info)``: ``runner(frames, goal_point, goal_image, goal_mode) -> {output:
    array}`` and ``info`` with ``model`` (the model config dict), ``spacing``, ``kind``."""
    fmt = artefact_format(path)
    if fmt == "msgpack":
        return FlaxRunner.load(path)
    meta_file = metadata_path(path)
    if not meta_file.is_file():
        raise FileNotFoundError(f"policy {path}: its metadata {meta_file.name} is missing")
    meta = json.loads(meta_file.read_text())
    blob = pathlib.Path(path).read_bytes()
    names = meta_io_names(meta)
    runner = StableHLORunner(blob, names=names) if fmt == "stablehlo" else \
        OnnxRunner(blob, names=names)
    return runner, meta


# ----------------------------------------------------------------------------- policy
class Policy:
    """An exported policy acting on one camera stream (batch 1), numpy in / numpy out."""

    def __init__(self, runner, info: dict):
        self.runner, self.info = runner, info
        model = info["model"]
        self.context = int(model["context"])         # k past frames (5 Hz) + the current one
        self.image_size = int(model["image_size"])
        self.horizon = int(model["horizon"])
        self.spacing = float(info.get("spacing", 0.25))
        self.cache = info.get("cache", "none")       # features: the artefact takes past features
        self.frames: np.ndarray | None = None        # [k+1, H, W, 3], oldest first
        self.features: np.ndarray | None = None      # cache=features: [k, C], oldest first
        self.goal_image: np.ndarray | None = None    # cache=features: the last goal image and
        self.goal_map: np.ndarray | None = None      # its feature map [1, h, w, C]
        self.last: dict | None = None                # the last call's outputs (batch 1)
        if self.cache == "features":
            if "feature_map_shape" not in info:
                raise ValueError("an older cache=features artefact (it takes goal_image, not "
                                 "goal_map): export it again")
            self.map_shape = tuple(int(d) for d in info["feature_map_shape"])   # (h, w, C)

    @classmethod
    def load(cls, path: str | pathlib.Path) -> Policy:
        """A ``policy.msgpack`` (or run folder), ``*.stablehlo`` or ``*.onnx`` export."""
        return cls(*load_runner(path))

    def reset(self) -> None:
        """Forget the frame (or feature) history and the cached goal map (a new episode): the
        next frame fills the history."""
        self.frames = self.features = self.goal_image = self.goal_map = None

    def _check_image(self, image, what: str) -> np.ndarray:
        image = np.asarray(image)
        s = self.image_size
        if image.shape != (s, s, 3) or image.dtype != np.uint8:
            raise ValueError(f"{what} must be uint8 [{s}, {s}, 3] (RGB, resized to the "
                             f"model's image_size), got {image.dtype} {list(image.shape)}")
        return image

    def push(self, frame) -> np.ndarray:
        """Add the current frame to the history (the first fills it) -> ``[k+1, H, W, 3]``."""
        frame = self._check_image(frame, "frame")
        if self.frames is None:
            self.frames = np.repeat(frame[None], self.context + 1, 0)
        else:
            self.frames = np.concatenate([self.frames[1:], frame[None]], 0)
        return self.frames

    def act(self, frame, goal_point_m=None, goal_image=None) -> np.ndarray:
        """Waypoints ``[T, 2]`` (metres, robot frame) of the most likely mode, for the current
        ``frame`` (uint8 ``[H, W, 3]``), the goal point ``[2]`` in metres in the robot frame
        and / or the goal image (uint8 ``[H, W, 3]``); the goal mode follows from which of the
        two are given (both: 3, point only: 2, image only: 1, neither: 0)."""
        point, image = goal_point_m is not None, goal_image is not None
        mode = (GoalMode.BOTH if point and image else GoalMode.POINT if point
                else GoalMode.IMAGE if image else GoalMode.NONE)
        s = self.image_size
        gi = None if goal_image is None else self._check_image(goal_image, "goal_image")
        gp = np.zeros((1, 2), np.float32) if goal_point_m is None else \
            np.asarray(goal_point_m, np.float32).reshape(1, 2)
        gm = np.array([int(mode)], np.int32)
        if self.cache == "features":
            out = self._act_cached(self._check_image(frame, "frame"), gp, self._goal_map(gi), gm)
        else:
            gi = np.zeros((s, s, 3), np.uint8) if gi is None else gi
            out = self.runner(self.push(frame)[None], gp, gi[None], gm)
        self.last = out
        best = int(np.argmax(out["mode_weights"][0]))
        return np.asarray(out["waypoints"][0, best], np.float32)

    def _zero_past(self) -> np.ndarray:
        return np.zeros((1, self.context, self.map_shape[-1]), np.float32)

    def _goal_map(self, image: np.ndarray | None) -> np.ndarray:
        """``[1, h, w, C]``: the cached map of the goal image; a goal image other (by value)
        than the last one's (or the first after a reset) is encoded by one call with it as
        ``frame`` (zero past features and goal map: ``frame_map`` depends on neither). No goal
        image: zeros."""
        if image is None:
            return np.zeros((1,) + self.map_shape, np.float32)
        if self.goal_image is None or not np.array_equal(image, self.goal_image):
            out = self.runner(image[None], self._zero_past(), np.zeros((1, 2), np.float32),
                              np.zeros((1,) + self.map_shape, np.float32),
                              np.array([int(GoalMode.NONE)], np.int32))
            self.goal_image, self.goal_map = image.copy(), out["frame_map"]
        return self.goal_map

    def _act_cached(self, frame: np.ndarray, goal_point, goal_map, goal_mode) -> dict:
        """One call of a ``cache=features`` artefact; pushes ``frame``'s feature. The first
        call after a reset first runs on zero past features for the frame's feature alone
        (it does not depend on them), fills the history with it and runs again."""
        goal = (goal_point, goal_map, goal_mode)
        if self.features is None:
            first = self.runner(frame[None], self._zero_past(), *goal)
            self.features = np.repeat(first["frame_feature"], self.context, 0)
        out = self.runner(frame[None], self.features[None], *goal)
        self.features = np.concatenate([self.features[1:], out["frame_feature"]], 0)
        return out


def controller(waypoints, robot: str = "wheeled", *, pd_index: int = PD_INDEX,
               dt: float = CONTROL_DT, v_max: float | None = None,
               w_max: float | None = None) -> tuple[float, float]:
    """``(v m/s, w rad/s)`` tracking waypoint ``pd_index`` (reached at ``(pd_index+1)*dt``)
    along the circular arc through it, clipped to the robot's limits: the simulator's rule
    (``envs.sidewalk.pd_control``). A point behind the robot (x <= 5 cm) turns it in place at
    full yaw rate towards the point's side."""
    if robot not in ROBOT_LIMITS and (v_max is None or w_max is None):
        raise ValueError(f"unknown robot {robot!r} (known: {', '.join(ROBOT_LIMITS)}); or "
                         f"give v_max and w_max")
    lv, lw = ROBOT_LIMITS.get(robot, (v_max, w_max))
    v_max = lv if v_max is None else v_max
    w_max = lw if w_max is None else w_max
    wp = np.nan_to_num(np.asarray(waypoints, np.float64).reshape(-1, 2))[pd_index]
    t = (pd_index + 1) * dt
    dx, dy = float(wp[0]), float(wp[1])
    chord = math.sqrt(dx * dx + dy * dy)
    theta = 2.0 * math.atan2(dy, dx)
    half = 1.0 if abs(theta) < 1e-4 else math.sin(theta / 2) / (theta / 2 + 1e-12)
    arc = chord / max(half, 1e-3)
    if dx > 0.05:
        v, w = arc / t, theta / t
    else:
        v, w = 0.0, math.copysign(1.0, dy) * w_max * (chord > 0.05) if dy else 0.0
    return float(min(max(v, 0.0), v_max)), float(min(max(w, -w_max), w_max))
