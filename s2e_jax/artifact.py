"""Deployable artefacts: ``s2e export RUN format=stablehlo|onnx`` and ``s2e check-export``.

The artefact is the program of ``models.inference.make_export_fn`` with the weights inside:

==================  ======  ======================  ==========================================
name                dtype   shape                   meaning
==================  ======  ======================  ==========================================
in  frames          uint8   [B, k+1, H, W, 3]       RGB history, oldest first, last = now, 5 Hz
in  goal_point      f32     [B, 2]                  goal in the robot frame, metres (x fwd)
in  goal_image      uint8   [B, H, W, 3]            RGB image taken at the goal
in  goal_mode       int32   [B]                     0 none, 1 image, 2 point, 3 both
out waypoints       f32     [B, M, T, 2]            every mode's trajectory, metres, robot frame
out mode_weights    f32     [B, M]                  mixture weights (sum to 1)
out velocity_scale  f32     [B, M]                  per-mode velocity scale (normalised units)
==================  ======  ======================  ==========================================

``cache=features`` (default name ``policy-cached[-fp16].FORMAT``) writes the program of
``make_cached_export_fn`` instead: the CNN runs once per call, on the current frame only; the
past frames come as their pooled features and the goal image as its feature map, and the
current frame's feature and map come back (``deploy.Policy`` pushes the feature into the
history and takes the map of a call with the goal image as ``frame`` as the goal map):

==================  ======  ======================  ==========================================
in  frame           uint8   [B, H, W, 3]            RGB frame now
in  past_features   f32     [B, k, C]               the last k frames' frame_feature, oldest 1st
in  goal_point      f32     [B, 2]                  as above
in  goal_map        f32     [B, h, w, C]            the goal image's frame_map (zeros: unused)
in  goal_mode       int32   [B]                     as above
out waypoints, mode_weights, velocity_scale         as above
out frame_feature   f32     [B, C]                  frame's pooled CNN feature map
out frame_map       f32     [B, h, w, C]            frame's CNN feature map
==================  ======  ======================  ==========================================

``frame_feature`` and ``frame_map`` depend on ``frame`` only. The metadata then records
``cache: "features"``, ``feature_width`` (C) and ``feature_map_shape`` ([h, w, C]);
``check-export`` takes the io names from the metadata's io table, so it still replays older
artefacts (a cached one of before took ``goal_image``).

The batch dimension ``B`` is symbolic in both formats (any batch size runs). ``precision=fp16``
stores the weights in float16 (cast to float32 inside the program); inputs and outputs are
float32 / uint8 / int32 as above either way.

At export the artefact is run on random inputs (and the recorded ones of ``inputs=FILE.npz``,
keys ``frames, goal_point, goal_image[, goal_mode]``; a cached export takes their last frame,
the flax features of the k before it and the flax map of the goal image; its random inputs
have standard normal past features and goal maps) against the flax policy in float32; an
element off by more than ``atol + rtol * |reference|`` (fp32: 2e-3 / 2e-4, fp16: 1e-2 / 1e-2)
fails the export and removes the artefact. Beside the artefact ``ARTEFACT.json`` holds the io
table, precision, parity errors, model config and the sha256 of the source policy and of the
artefact; ``ARTEFACT.inputs.npz`` holds the traced inputs and the reference outputs (keys
``SET.input.NAME`` / ``SET.reference.NAME``, SET random | recorded, NAME of the io table).
``s2e check-export ARTEFACT`` replays that check from those two files.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import logging
import pathlib
import time

import numpy as np

from s2e_jax import config as config_lib
from s2e_jax import deploy, export
from s2e_jax.config import ConfigError
from s2e_jax.models.config import GoalMode, ModelConfig
from s2e_jax.models.inference import make_cached_export_fn, make_export_fn, make_frame_maps
from s2e_jax.restore import load_any, restore_run

TOLERANCES = {"fp32": (2e-3, 2e-4), "fp16": (1e-2, 1e-2)}        # (rtol, atol)
META_FORMAT, META_VERSION = "s2e-artefact", 1
SETS = ("random", "recorded")


class ExportError(ValueError):
    """An export that fails its parity check or cannot be built."""


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def io_table(model: dict, anchors: int, cache: str = "none",
             fmap: tuple[int, int, int] | None = None) -> dict:
    """Names, dtypes, shapes (``B`` symbolic) and meaning of the artefact's inputs / outputs
    (``cache=features``: ``fmap`` is the CNN feature map's shape ``(h, w, C)``)."""
    k, s, t = model["context"], model["image_size"], model["horizon"]
    row = lambda n, d, sh, doc: dict(name=n, dtype=d, shape=sh, doc=doc)
    if cache == "features":
        h, w, c = fmap
        seen = [row("frame", "uint8", ["B", s, s, 3], "RGB frame now, NHWC"),
                row("past_features", "float32", ["B", k, c],
                    "the last k frames' frame_feature, oldest first, 0.2 s apart")]
        goal = row("goal_map", "float32", ["B", h, w, c],
                   "the goal image's frame_map (zeros when unused)")
        feature = [row("frame_feature", "float32", ["B", c],
                       "the frame's pooled CNN feature map (push into past_features)"),
                   row("frame_map", "float32", ["B", h, w, c],
                       "the frame's CNN feature map (of a goal image: its goal_map)")]
    else:
        seen = [row("frames", "uint8", ["B", k + 1, s, s, 3],
                    "RGB frame history NHWC, oldest first, last = now, 0.2 s apart")]
        goal = row("goal_image", "uint8", ["B", s, s, 3], "RGB image taken at the goal")
        feature = []
    return dict(
        inputs=seen + [
            row("goal_point", "float32", ["B", 2], "goal in the robot frame, metres"),
            goal,
            row("goal_mode", "int32", ["B"],
                ", ".join(f"{int(m)} {m.name.lower()}" for m in GoalMode))],
        outputs=[row("waypoints", "float32", ["B", anchors, t, 2],
                     "every mode's trajectory, metres, robot frame (x forward, y left)"),
                 row("mode_weights", "float32", ["B", anchors], "mixture weights"),
                 row("velocity_scale", "float32", ["B", anchors],
                     "per-mode velocity scale (normalised by the waypoint spacing)")]
        + feature)


def random_inputs(model: dict, n: int = 4, seed: int = 0, cache: str = "none",
                  fmap: tuple[int, int, int] | None = None) -> dict:
    """Random inputs of batch ``n`` (``cache=features``: standard normal past features
    ``[n, k, C]`` and goal maps ``[n, h, w, C]``, ``fmap = (h, w, C)``)."""
    rng = np.random.default_rng(seed)
    k1, s = model["context"] + 1, model["image_size"]
    x = dict(frames=rng.integers(0, 256, (n, k1, s, s, 3), dtype=np.uint8),
             goal_point=(rng.normal(size=(n, 2)) * 3.0).astype(np.float32),
             goal_image=rng.integers(0, 256, (n, s, s, 3), dtype=np.uint8),
             goal_mode=(np.arange(n) % 4).astype(np.int32))
    if cache != "features":
        return x
    past = rng.normal(size=(n, k1 - 1, fmap[-1])).astype(np.float32)
    goal_map = rng.normal(size=(n,) + tuple(fmap)).astype(np.float32)
    del x["goal_image"]
    return dict(frame=x.pop("frames")[:, -1], past_features=past, goal_point=x["goal_point"],
                goal_map=goal_map, goal_mode=x["goal_mode"])


def cached_inputs(x: dict, maps) -> dict:
    """Frame-history inputs -> those of a ``cache=features`` artefact: the last frame, the
    pooled feature maps ``maps(frames[:, :k]).mean((2, 3)) [N, k, C]`` of the ones before it
    and the goal image's map ``maps(goal_image) [N, h, w, C]``."""
    frames = x["frames"]
    past = np.asarray(maps(frames[:, :-1]), np.float32).mean((2, 3))
    return dict(frame=frames[:, -1], past_features=past, goal_point=x["goal_point"],
                goal_map=np.asarray(maps(x["goal_image"]), np.float32),
                goal_mode=x["goal_mode"])


def recorded_inputs(path: str) -> dict:
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    missing = {"frames", "goal_point", "goal_image"} - d.keys()
    if missing:
        raise ExportError(f"inputs {path}: missing {sorted(missing)}")
    n = d["frames"].shape[0]
    return dict(frames=d["frames"].astype(np.uint8),
                goal_point=d["goal_point"].astype(np.float32),
                goal_image=d["goal_image"].astype(np.uint8),
                goal_mode=d.get("goal_mode", np.full((n,), int(GoalMode.BOTH))).astype(np.int32))


def parity(out: dict, ref: dict, rtol: float, atol: float) -> dict:
    """Per output: ``max_abs``, ``max_rel`` (error / max(|ref|, atol)) and ``pass``
    (every element within ``atol + rtol * |ref|``)."""
    res = {}
    for name in ref:
        a, r = np.asarray(out[name], np.float64), np.asarray(ref[name], np.float64)
        if a.shape != r.shape:
            res[name] = dict(max_abs=float("inf"), max_rel=float("inf"), ok=False,
                             error=f"shape {list(a.shape)} != reference {list(r.shape)}")
            continue
        err = np.abs(a - r)
        ok = bool(np.all(err <= atol + rtol * np.abs(r)))      # False on NaN too
        res[name] = dict(max_abs=float(err.max(initial=0.0)),
                         max_rel=float((err / np.maximum(np.abs(r), atol)).max(initial=0.0)),
                         ok=ok)
    return res


def _source(run: str, step: int | None):
    """``(params, anchors, ModelConfig, header, source info)`` of a policy file or run."""
    p = pathlib.Path(run)
    policy_file = p / "policy.msgpack" if p.is_dir() and not (p / "checkpoints").is_dir() else p
    if policy_file.is_file():
        params, anchors, model, header = load_any(policy_file)
        src = dict(path=str(policy_file), sha256=sha256_file(policy_file),
                   what="sha256 of the exported policy file")
    else:
        import flax.serialization

        from s2e_jax import config as config_lib

        tree, header = restore_run(run, step)
        params, anchors = tree["params"], tree["anchors"]
        model = config_lib.from_dict(ModelConfig, header["model"])
        header = {"kind": "bc", **header}
        blob = flax.serialization.msgpack_serialize(
            {"params": flax.serialization.to_state_dict(params), "anchors": anchors})
        src = dict(path=str(run), step=header.get("step"),
                   sha256=hashlib.sha256(blob).hexdigest(),
                   what="sha256 of the msgpack of the checkpoint's params and anchors")
    return params, anchors, model, header, src


def _fp16(params):
    import jax

    def cast(x):
        x = np.asarray(x)
        return x.astype(np.float16) if x.dtype in (np.float32, np.float64) else x

    return jax.tree.map(cast, params)


def _specs(model: dict, batch, cache: str = "none", fmap: tuple[int, int, int] | None = None):
    import jax
    import jax.numpy as jp

    k, s = model["context"], model["image_size"]
    spec = jax.ShapeDtypeStruct
    if cache == "none":
        seen, goal = [spec((batch, k + 1, s, s, 3), jp.uint8)], spec((batch, s, s, 3), jp.uint8)
    else:
        seen = [spec((batch, s, s, 3), jp.uint8), spec((batch, k, fmap[-1]), jp.float32)]
        goal = spec((batch,) + tuple(fmap), jp.float32)
    return seen + [spec((batch, 2), jp.float32), goal, spec((batch,), jp.int32)]


def build_stablehlo(fn, model: dict, platforms: tuple[str, ...], cache: str = "none",
                    fmap: tuple[int, int, int] | None = None) -> bytes:
    import jax

    (b,) = jax.export.symbolic_shape("B")
    exp = jax.export.export(jax.jit(fn), platforms=tuple(platforms))(
        *_specs(model, b, cache, fmap))
    return bytes(exp.serialize())


def build_onnx(fn, model: dict, cache: str = "none",
               fmap: tuple[int, int, int] | None = None) -> bytes:
    try:
        from jax2onnx import to_onnx
    except ImportError as e:
        raise ExportError(f"format=onnx needs jax2onnx and onnxruntime "
                          f"(pip install jax2onnx onnxruntime): {e}") from e
    logging.getLogger("onnx_ir").setLevel(logging.ERROR)     # one warning per constant
    names_in, names_out = deploy.io_names(cache)
    m = to_onnx(fn, inputs=_specs(model, "B", cache, fmap), input_names=list(names_in),
                output_names=list(names_out), model_name="s2e_policy")
    return m.SerializeToString()


def export_artefact(cfg) -> pathlib.Path:
    """``s2e export RUN format=stablehlo|onnx [cache=features]``: build, check parity, write
    artefact + json + npz (all or nothing). ``cfg``: an ``export.ExportConfig``."""
    import jax
    import jax.numpy as jp

    if cfg.precision not in TOLERANCES:
        raise config_lib.ConfigError(f"precision must be fp32 or fp16, got {cfg.precision!r}")
    if cfg.cache not in deploy.CACHES:
        raise config_lib.ConfigError(f"cache must be none or features, got {cfg.cache!r}")
    cached = cfg.cache == "features"
    params, anchors, model_cfg, header, src = _source(cfg.run, cfg.step)
    model = config_lib.to_dict(model_cfg)
    kind, spacing = header.get("kind", "bc"), float(header["spacing"])
    if cfg.out:
        out = pathlib.Path(cfg.out)
    else:
        base = pathlib.Path(cfg.run)
        base = base.parent if base.is_file() else base
        out = base / (f"policy{'-cached' if cached else ''}"
                      f"{'-fp16' if cfg.precision == 'fp16' else ''}.{cfg.format}")
    maps = make_frame_maps(model_cfg, params, kind=kind)
    s = model_cfg.image_size
    fmap = tuple(int(d) for d in jax.eval_shape(
        maps, jax.ShapeDtypeStruct((1, s, s, 3), jp.uint8)).shape[1:]) if cached else None
    make = make_cached_export_fn if cached else make_export_fn
    weights = _fp16(params) if cfg.precision == "fp16" else params
    fn = make(model_cfg, weights, anchors, kind=kind, spacing=spacing)
    t0 = time.perf_counter()
    if cfg.format == "stablehlo":
        blob = build_stablehlo(fn, model, cfg.platforms, cfg.cache, fmap)
    else:
        blob = build_onnx(fn, model, cfg.cache, fmap)
    build_s = time.perf_counter() - t0

    sets = {"random": random_inputs(model, seed=cfg.seed, cache=cfg.cache, fmap=fmap)}
    if cfg.inputs:
        rec = recorded_inputs(cfg.inputs)
        sets["recorded"] = cached_inputs(rec, maps) if cached else rec
    ref_fn = jax.jit(make(model_cfg, params, anchors, kind=kind, spacing=spacing))
    runner = deploy.StableHLORunner(blob, cfg.cache) if cfg.format == "stablehlo" else \
        deploy.OnnxRunner(blob, cache=cfg.cache)
    names_in, names_out = deploy.io_names(cfg.cache)
    rtol, atol = TOLERANCES[cfg.precision]
    results, npz = {}, {}
    for name, x in sets.items():
        ref = dict(zip(names_out, map(np.asarray, ref_fn(*(x[k] for k in names_in))),
                       strict=True))
        got = runner(*(x[k] for k in names_in))
        results[name] = parity(got, ref, rtol, atol)
        npz.update({f"{name}.input.{k}": v for k, v in x.items()})
        npz.update({f"{name}.reference.{k}": v for k, v in ref.items()})
    failed = [f"{s}/{o} (max abs {r['max_abs']:.3g}, max rel {r['max_rel']:.3g})"
              for s, rs in results.items() for o, r in rs.items() if not r["ok"]]
    if failed:
        raise ExportError(f"export {cfg.format} {cfg.precision}: parity check failed for "
                          f"{', '.join(failed)} (rtol {rtol}, atol {atol}); nothing written")

    out.parent.mkdir(parents=True, exist_ok=True)
    meta_file, npz_file = deploy.metadata_path(out), deploy.inputs_path(out)
    tmp = [p.with_name(f".{p.name}.tmp") for p in (out, meta_file, npz_file)]
    try:
        tmp[0].write_bytes(blob)
        with open(tmp[2], "wb") as f:
            np.savez(f, **npz)
        meta = dict(
            format=META_FORMAT, version=META_VERSION, artefact_format=cfg.format,
            artefact=out.name, artefact_sha256=hashlib.sha256(blob).hexdigest(),
            inputs_file=npz_file.name, inputs_sha256=sha256_file(tmp[2]),
            precision=cfg.precision, cache=cfg.cache,
            **(dict(feature_width=fmap[-1], feature_map_shape=list(fmap)) if cached else {}),
            batch="symbolic (B: any size)",
            platforms=list(cfg.platforms) if cfg.format == "stablehlo" else ["onnxruntime"],
            **io_table(model, int(np.asarray(anchors).shape[0]), cfg.cache, fmap),
            tolerance=dict(rtol=rtol, atol=atol, rule="|artefact - ref| <= atol + rtol*|ref|"),
            parity=results, passed=True, model=model, kind=kind, spacing=spacing,
            step=header.get("step"), source=src, build_s=round(build_s, 2),
            created=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            versions=_versions(cfg.format))
        tmp[1].write_text(json.dumps(meta, indent=1))
        for t, p in zip(tmp, (out, meta_file, npz_file), strict=True):
            t.replace(p)
    finally:
        for t in tmp:
            t.unlink(missing_ok=True)
    worst = {o: max(results[s][o]["max_abs"] for s in results) for o in names_out}
    print(f"exported {kind} policy ({cfg.format}, {cfg.precision}, cache {cfg.cache}) -> "
          f"{out}; parity PASS, "
          "max abs " + ", ".join(f"{o} {v:.2e}" for o, v in worst.items()))
    return out


def export_run(cfg) -> pathlib.Path:
    """``s2e export``: an ``ExportConfig`` of any format; msgpack goes to ``export.run``."""
    if cfg.format not in ("msgpack", "stablehlo", "onnx"):
        raise ConfigError(f"format must be msgpack, stablehlo or onnx, got {cfg.format!r}")
    return export.run(cfg) if cfg.format == "msgpack" else export_artefact(cfg)


def _versions(fmt: str) -> dict:
    import importlib.metadata as md

    names = ["jax", "jaxlib", "flax"] + (["jax2onnx", "onnx", "onnxruntime"]
                                         if fmt == "onnx" else [])
    out = {}
    for n in names:
        try:
            out[n] = md.version(n)
        except md.PackageNotFoundError:
            pass
    return out


# ----------------------------------------------------------------------------- check-export
@dataclasses.dataclass(frozen=True)
class CheckExportConfig:
    artefact: str = ""            # a .stablehlo / .onnx file written by `s2e export`
    repeats: int = 50             # latency: timed batch-1 calls after 3 warm-up calls


def check_presets() -> dict[str, CheckExportConfig]:
    return {"default": CheckExportConfig()}


def check_export(path, repeats: int = 50) -> dict:
    """Replay an artefact's parity check from its ``.json`` and ``.inputs.npz``: per output
    max abs / rel error and PASS / FAIL, median batch-1 latency, and whether the hashes of the
    artefact, the inputs file and (when it is still there) the source policy match."""
    path = pathlib.Path(path)
    report = dict(artefact=str(path), passed=False, errors=[])
    meta_file, npz_file = deploy.metadata_path(path), deploy.inputs_path(path)
    for p in (path, meta_file, npz_file):
        if not p.is_file():
            report["errors"].append(f"{p} is missing")
    if report["errors"]:
        return report
    meta = json.loads(meta_file.read_text())
    hashes = dict(artefact=sha256_file(path) == meta["artefact_sha256"],
                  inputs=sha256_file(npz_file) == meta["inputs_sha256"])
    src = pathlib.Path(meta["source"]["path"])
    if src.is_file():
        hashes["source"] = sha256_file(src) == meta["source"]["sha256"]
    report["hashes"] = hashes
    report["errors"] += [f"sha256 of the {k} differs from the metadata"
                         for k, ok in hashes.items() if not ok]
    rtol, atol = meta["tolerance"]["rtol"], meta["tolerance"]["atol"]
    names_in, names_out = deploy.meta_io_names(meta)        # older cached: goal_image in
    try:
        blob = path.read_bytes()
        runner = deploy.StableHLORunner(blob, names=(names_in, names_out)) \
            if meta["artefact_format"] == "stablehlo" \
            else deploy.OnnxRunner(blob, names=(names_in, names_out))
    except Exception as e:  # noqa: BLE001 - a corrupt artefact raises anything
        report["errors"].append(f"the artefact does not load: {type(e).__name__}: {e}"[:300])
        return report
    with np.load(npz_file) as z:
        data = {k: z[k] for k in z.files}
    report["parity"] = {}
    for s in SETS:
        if f"{s}.input.{names_in[0]}" not in data:
            continue
        x = [data[f"{s}.input.{k}"] for k in names_in]
        ref = {k: data[f"{s}.reference.{k}"] for k in names_out}
        try:
            report["parity"][s] = parity(runner(*x), ref, rtol, atol)
        except Exception as e:  # noqa: BLE001
            report["errors"].append(f"the artefact fails on the {s} inputs: {e}"[:300])
    x1 = [data[f"random.input.{k}"][:1] for k in names_in]
    for _ in range(3):
        runner(*x1)
    times = []
    for _ in range(max(repeats, 1)):
        t = time.perf_counter()
        runner(*x1)
        times.append(time.perf_counter() - t)
    report["latency_ms_p50"] = float(np.median(times) * 1e3)
    ok = all(r["ok"] for rs in report["parity"].values() for r in rs.values())
    report["passed"] = bool(ok and report["parity"] and not report["errors"])
    return report


def check_run(cfg: CheckExportConfig) -> dict:
    """``s2e check-export ARTEFACT``: prints the report; exit 1 (an error) on any FAIL."""
    if not cfg.artefact:
        raise config_lib.ConfigError("check-export needs ARTEFACT (a .stablehlo or .onnx file)")
    r = check_export(cfg.artefact, cfg.repeats)
    for s, rs in r.get("parity", {}).items():
        for o, v in rs.items():
            print(f"{s:8s} {o:15s} max abs {v['max_abs']:.3e}  max rel {v['max_rel']:.3e}  "
                  f"{'PASS' if v['ok'] else 'FAIL'}")
    if "latency_ms_p50" in r:
        print(f"latency (batch 1, median of {cfg.repeats}): {r['latency_ms_p50']:.2f} ms")
    if "hashes" in r:
        print("hashes: " + ", ".join(f"{k} {'match' if v else 'DIFFER'}"
                                     for k, v in r["hashes"].items()))
    for e in r["errors"]:
        print(f"error: {e}")
    print("PASS" if r["passed"] else "FAIL")
    if not r["passed"]:
        raise CheckFailed(f"{cfg.artefact}: FAIL")
    return r


class CheckFailed(RuntimeError):
    """check-export found a failure (the CLI exits 1)."""

    exit_code = 1
