"""Deployable exports (s2e export format=stablehlo|onnx, s2e check-export) and s2e_jax.deploy."""

import json
import os
import pathlib
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from s2e_jax import artifact, deploy
from s2e_jax.artifact import export_run
from s2e_jax.cli import main
from s2e_jax.export import ExportConfig

FORMATS = [("stablehlo", "fp32"), ("stablehlo", "fp16"), ("onnx", "fp32")]


def _have_onnx() -> bool:
    try:
        import jax2onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def _params(fmt):
    marks = [] if fmt != "onnx" or _have_onnx() else [
        pytest.mark.skip(reason="jax2onnx / onnxruntime not installed")]
    return marks


@pytest.fixture(scope="module")
def artefacts(exported, tmp_path_factory):
    """``{(format, precision[, cache]): path}`` exported from the conftest policy (each built
    once)."""
    root = tmp_path_factory.mktemp("artefacts")
    src = root / "policy.msgpack"
    shutil.copy(exported[0], src)
    built = {}

    def get(fmt, precision, cache="none"):
        if (fmt, precision, cache) not in built:
            built[fmt, precision, cache] = export_run(ExportConfig(
                run=str(src), format=fmt, precision=precision, cache=cache))
        return built[fmt, precision, cache]

    return get


@pytest.mark.parametrize("fmt,precision",
                         [pytest.param(f, p, marks=_params(f)) for f, p in FORMATS])
def test_export_passes_parity_and_writes_metadata_and_inputs(artefacts, fmt, precision):
    path = artefacts(fmt, precision)
    assert path.suffix == f".{fmt}" and path.is_file()
    meta = json.loads(deploy.metadata_path(path).read_text())
    assert meta["passed"] and meta["precision"] == precision
    assert meta["artefact_sha256"] == artifact.sha256_file(path)
    assert meta["source"]["sha256"] == artifact.sha256_file(meta["source"]["path"])
    assert [r["name"] for r in meta["inputs"]] == list(deploy.INPUTS)
    assert [r["name"] for r in meta["outputs"]] == list(deploy.OUTPUTS)
    assert meta["outputs"][0]["shape"] == ["B", 4, 4, 2]            # tiny: 4 anchors, T = 4
    assert meta["model"]["context"] == 2
    rtol, atol = artifact.TOLERANCES[precision]
    assert meta["tolerance"]["rtol"] == rtol and meta["tolerance"]["atol"] == atol
    for out in deploy.OUTPUTS:
        r = meta["parity"]["random"][out]
        assert r["ok"] and r["max_abs"] <= atol + rtol * 10
    with np.load(deploy.inputs_path(path)) as z:
        assert z["random.input.frames"].dtype == np.uint8
        assert z["random.input.frames"].shape == (4, 3, 16, 16, 3)
        assert z["random.reference.waypoints"].shape == (4, 4, 4, 2)
    # the program runs at another batch size than the traced one (symbolic B)
    policy = deploy.Policy.load(path)
    wp = policy.act(np.zeros((16, 16, 3), np.uint8), [2.0, 0.5])
    assert wp.shape == (4, 2) and wp.dtype == np.float32


def test_artefact_acts_like_the_flax_policy(exported, artefacts):
    """Policy.load of the msgpack and of the StableHLO export pick the action make_policy
    picks (most likely mode x scale x spacing)."""
    import jax
    import jax.numpy as jp

    from s2e_jax.models import inference
    from s2e_jax.restore import load_any

    params, anchors, model, header = load_any(exported[0])
    pol = inference.make_policy(model, params, anchors, spacing=header["spacing"], goal="both")
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    goal_img = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    gp = np.array([3.0, -1.0], np.float32)
    obs = dict(frames=jp.asarray(np.repeat(frame[None, None], 3, 1)),
               goal_point=jp.asarray(gp[None]), goal_image=jp.asarray(goal_img[None]))
    ref = np.asarray(pol(obs, jax.random.PRNGKey(0)))[0]
    for path in (exported[0], artefacts("stablehlo", "fp32")):
        got = deploy.Policy.load(path).act(frame, gp, goal_img)
        np.testing.assert_allclose(got, ref, rtol=2e-3, atol=2e-4)


def test_check_export_passes_then_fails_on_a_corrupt_artefact_or_reference(artefacts, tmp_path,
                                                                           capsys):
    path = tmp_path / "p.stablehlo"
    src = artefacts("stablehlo", "fp32")
    for a, b in ((src, path), (deploy.metadata_path(src), deploy.metadata_path(path)),
                 (deploy.inputs_path(src), deploy.inputs_path(path))):
        shutil.copy(a, b)
    assert main(["check-export", str(path), "repeats=3"]) == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "FAIL" not in out and "artefact match" in out and "latency" in out

    # tamper the stored reference: parity fails and the inputs' hash differs
    with np.load(deploy.inputs_path(path)) as z:
        data = {k: z[k] for k in z.files}
    data["random.reference.waypoints"] = data["random.reference.waypoints"] + 0.1
    np.savez(deploy.inputs_path(path), **data)
    assert main(["check-export", str(path), "repeats=1"]) == 1
    out = capsys.readouterr().out
    assert "waypoints" in out and "FAIL" in out and "inputs DIFFER" in out
    shutil.copy(deploy.inputs_path(src), deploy.inputs_path(path))
    assert main(["check-export", str(path), "repeats=1"]) == 0
    capsys.readouterr()

    # corrupt the artefact: its hash differs (and it no longer loads)
    blob = bytearray(path.read_bytes())
    blob[len(blob) // 2: len(blob) // 2 + 64] = bytes(64)
    path.write_bytes(bytes(blob))
    assert main(["check-export", str(path), "repeats=1"]) == 1
    out = capsys.readouterr().out
    assert "artefact DIFFER" in out and out.strip().endswith("FAIL")


@pytest.mark.skipif(not _have_onnx(), reason="jax2onnx / onnxruntime not installed")
def test_check_export_onnx_fails_on_a_corrupt_artefact(artefacts, tmp_path, capsys):
    src = artefacts("onnx", "fp32")
    path = tmp_path / "p.onnx"
    for a, b in ((src, path), (deploy.metadata_path(src), deploy.metadata_path(path)),
                 (deploy.inputs_path(src), deploy.inputs_path(path))):
        shutil.copy(a, b)
    assert main(["check-export", str(path), "repeats=2"]) == 0
    path.write_bytes(path.read_bytes()[:-1000])
    assert main(["check-export", str(path), "repeats=1"]) == 1
    assert capsys.readouterr().out.strip().endswith("FAIL")


def test_failed_parity_leaves_no_artefact(exported, tmp_path, monkeypatch):
    monkeypatch.setitem(artifact.TOLERANCES, "fp32", (0.0, -1.0))   # nothing can pass
    out = tmp_path / "x.stablehlo"
    with pytest.raises(artifact.ExportError, match="parity check failed"):
        export_run(ExportConfig(run=exported[0], out=str(out), format="stablehlo"))
    assert list(tmp_path.iterdir()) == []


def test_export_rejects_bad_format_and_fp16_msgpack(exported):
    from s2e_jax.config import ConfigError

    with pytest.raises(ConfigError, match="format"):
        export_run(ExportConfig(run=exported[0], format="tflite"))
    with pytest.raises(ConfigError, match="fp16"):
        export_run(ExportConfig(run=exported[0], precision="fp16"))


@pytest.mark.slow   # an env / export compile of its own: the full suite runs it
def test_deploy_loop_runs_without_mujoco(artefacts, exported):
    """A robot-side loop (load, act on camera frames, controller) in a fresh process imports
    neither mujoco nor the simulator (only the config leaf of ``envs``); the StableHLO path
    not even flax, the ONNX path not even jax (cached artefacts too)."""
    code = textwrap.dedent("""
        import sys
        import numpy as np
        from s2e_jax.deploy import Policy, controller
        p = Policy.load(sys.argv[1])
        for i in range(4):
            wp = p.act(np.full((16, 16, 3), 10 * i, np.uint8), [3.0, 0.5])
            v, w = controller(wp, "wheeled")
            assert wp.shape == (4, 2) and np.isfinite([v, w]).all()
        sim = ("mujoco", "brax", "envs.sidewalk", "envs.robots", "envs.scene", "envs.render")
        bad = [m for m in sim if m in sys.modules]
        assert not bad, bad
        if sys.argv[1].endswith(".stablehlo"):
            assert "flax" not in sys.modules
        if sys.argv[1].endswith(".onnx"):
            assert "jax" not in sys.modules
        print("ok")
    """)
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    paths = [artefacts("stablehlo", "fp32"), exported[0], artefacts("stablehlo", "fp32",
                                                                    "features")]
    if _have_onnx():
        paths.append(artefacts("onnx", "fp32", "features"))
    for path in paths:
        r = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                           text=True, env=env, timeout=300)
        assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


class _Recorder:
    """A runner that records the frames it is given and returns a fixed 2-mode answer."""

    def __init__(self):
        self.calls = []

    def __call__(self, frames, goal_point, goal_image, goal_mode):
        self.calls.append((frames.copy(), goal_point.copy(), goal_mode.copy()))
        wp = np.stack([np.zeros((4, 2)), np.ones((4, 2))])[None].astype(np.float32)
        return dict(waypoints=wp, mode_weights=np.array([[0.3, 0.7]], np.float32),
                    velocity_scale=np.ones((1, 2), np.float32))


def test_history_repeats_the_first_frame_then_drops_the_oldest():
    rec = _Recorder()
    k = 2
    p = deploy.Policy(rec, dict(model=dict(context=k, image_size=4, horizon=4), spacing=0.25))
    frame = lambda i: np.full((4, 4, 3), i, np.uint8)
    wp = p.act(frame(1), [1.0, 0.0])
    np.testing.assert_array_equal(wp, np.ones((4, 2)))            # the most likely mode
    first = rec.calls[0][0][0]
    assert first.shape == (k + 1, 4, 4, 3) and (first == 1).all()  # the frame, k+1 times
    for i in range(2, k + 3):                                       # k+1 more calls
        p.act(frame(i), [1.0, 0.0])
    ids = lambda c: [int(f[0, 0, 0]) for f in c[0][0]]
    assert ids(rec.calls[1]) == [1, 1, 2]
    assert ids(rec.calls[2]) == [1, 2, 3]                           # oldest first, now last
    assert ids(rec.calls[-1]) == [k + 0, k + 1, k + 2]              # frame 1 is gone
    p.reset()
    p.act(frame(9), None, np.zeros((4, 4, 3), np.uint8))
    assert ids(rec.calls[-1]) == [9, 9, 9]
    assert [int(c[2][0]) for c in rec.calls] == [2] * (k + 2) + [1]  # point only, image only
    with pytest.raises(ValueError, match="uint8"):
        p.act(np.zeros((5, 4, 3), np.uint8), [1.0, 0.0])


@pytest.mark.parametrize("robot", ["wheeled", "quadruped", "humanoid"])
def test_controller_matches_the_env(robot):
    import jax.numpy as jp

    from envs.config import EnvConfig
    from envs.robots import ROBOTS
    from envs.sidewalk import pd_control

    cls = ROBOTS[robot]
    assert deploy.ROBOT_LIMITS[robot] == (cls.v_max, cls.w_max)
    cfg = EnvConfig()
    assert (deploy.PD_INDEX, deploy.CONTROL_DT) == (cfg.pd_index, cfg.control_dt)
    cases = [[0.1, 0.0], [0.2, 0.0], [0.2, 0.05], [0.15, -0.1], [0.3, 0.3], [2.0, 0.0],
             [0.5, -1.0], [0.0, 0.0], [-0.3, 0.2], [-0.3, -0.2], [0.02, 0.0], [0.04, -0.3],
             [0.3, 1e-6], [float("nan"), 0.1]]
    for xy in cases:
        wp = np.zeros((10, 2), np.float32)
        wp[:, :] = np.linspace(0.2, 1.0, 10)[:, None] * 3.0           # other waypoints differ
        wp[cfg.pd_index] = xy
        v, w = deploy.controller(wp, robot)
        ev, ew = pd_control(jp.nan_to_num(jp.asarray(wp)), cfg.pd_index, cfg.control_dt,
                            cls.v_max, cls.w_max)
        np.testing.assert_allclose([v, w], [float(ev), float(ew)], rtol=1e-5, atol=1e-6,
                                   err_msg=f"{robot} {xy}")


def test_controller_hand_values():
    t = 0.4                                                          # waypoint 1: 2 x 0.2 s
    assert deploy.controller([[0.1, 0], [0.2, 0]]) == pytest.approx((0.2 / t, 0.0))
    v, w = deploy.controller([[0, 0], [0.2, 0.2]], v_max=9, w_max=9)  # quarter circle, r=0.2
    assert v == pytest.approx(0.2 * np.pi / 2 / t, rel=1e-5) and w == pytest.approx(np.pi / 2 / t)
    assert deploy.controller([[0, 0], [0.2, 0.2]])[1] == 1.5          # clipped to w_max
    assert deploy.controller([[0, 0], [5.0, 0]]) == (1.5, 0.0)       # clipped to v_max
    assert deploy.controller([[0, 0], [5.0, 0]], "humanoid") == (1.0, 0.0)
    assert deploy.controller([[0, 0], [-1.0, 0.5]]) == (0.0, 1.5)    # behind, left: turn
    assert deploy.controller([[0, 0], [-1.0, -0.5]]) == (0.0, -1.5)
    assert deploy.controller([[0, 0], [0.0, 0.0]]) == (0.0, 0.0)
    with pytest.raises(ValueError, match="unknown robot"):
        deploy.controller([[0, 0], [1, 0]], "tank")
    assert pathlib.Path(deploy.__file__).read_text().count("import mujoco") == 0


def test_export_fn_of_an_rl_policy_acts_like_make_rl_policy():
    import dataclasses

    import jax
    import jax.numpy as jp

    from s2e_jax.models import inference
    from s2e_jax.models.config import named
    from s2e_jax.models.rl import RLPolicy

    model = dataclasses.replace(named("tiny"), num_anchors=4)
    rng = np.random.default_rng(2)
    obs = dict(frames=jp.asarray(rng.integers(0, 256, (2, 3, 16, 16, 3), dtype=np.uint8)),
               goal_point=jp.asarray([[2.0, 1.0], [-1.0, 3.0]], jp.float32),
               goal_image=jp.asarray(rng.integers(0, 256, (2, 16, 16, 3), dtype=np.uint8)))
    anchors = np.array([[4.0, 0.0], [3.0, 2.0], [3.0, -2.0], [1.0, 0.0]], np.float32)
    params = RLPolicy(model).init(jax.random.PRNGKey(0), obs, jp.array([3, 3]),
                                  anchors)["params"]
    ref = inference.make_rl_policy(model, params, anchors, goal="both")(obs, None)
    wp, weights, _ = inference.make_export_fn(model, params, anchors, kind="rl")(
        obs["frames"], obs["goal_point"], obs["goal_image"], jp.array([3, 3], jp.int32))
    best = np.asarray(wp)[np.arange(2), np.argmax(np.asarray(weights), -1)]
    np.testing.assert_allclose(best, np.asarray(ref), rtol=1e-5, atol=1e-6)


def test_export_checks_recorded_inputs_too(exported, tmp_path, capsys):
    rng = np.random.default_rng(5)
    rec = tmp_path / "obs.npz"
    frame = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    np.savez(rec, frames=np.repeat(frame[None, None], 3, 1),          # an episode's first obs
             goal_point=np.array([[4.0, -0.5]], np.float32),
             goal_image=rng.integers(0, 256, (1, 16, 16, 3), dtype=np.uint8))
    out = export_run(ExportConfig(run=exported[0], out=str(tmp_path / "p.stablehlo"),
                                  format="stablehlo", inputs=str(rec)))
    meta = json.loads(deploy.metadata_path(out).read_text())
    assert set(meta["parity"]) == {"random", "recorded"}
    with np.load(deploy.inputs_path(out)) as z:
        assert z["recorded.input.goal_mode"].tolist() == [3]
    assert main(["check-export", str(out), "repeats=1"]) == 0
    assert "recorded" in capsys.readouterr().out


# ----------------------------------------------------------------------------- cache=features
C = 8                                           # tiny: cnn_widths (8,)


def test_cached_export_passes_parity_and_lists_the_cached_io(artefacts, capsys):
    from s2e_jax.models import inference

    assert (deploy.CACHED_INPUTS, deploy.CACHED_OUTPUTS) == (inference.CACHED_INPUTS,
                                                             inference.CACHED_OUTPUTS)
    path = artefacts("stablehlo", "fp32", "features")
    assert path.name == "policy-cached.stablehlo"
    meta = json.loads(deploy.metadata_path(path).read_text())
    assert meta["passed"] and meta["cache"] == "features" and meta["feature_width"] == C
    h, w, c = meta["feature_map_shape"]
    assert c == C and h * w > 1                                     # the model's, not pooled
    io = {r["name"]: r["shape"] for r in meta["inputs"] + meta["outputs"]}
    assert [r["name"] for r in meta["inputs"]] == list(deploy.CACHED_INPUTS)
    assert [r["name"] for r in meta["outputs"]] == list(deploy.CACHED_OUTPUTS)
    assert io["frame"] == ["B", 16, 16, 3] and io["past_features"] == ["B", 2, C]
    assert io["goal_map"] == io["frame_map"] == ["B", h, w, C]
    assert io["frame_feature"] == ["B", C] and io["waypoints"] == ["B", 4, 4, 2]
    assert set(meta["parity"]["random"]) == set(deploy.CACHED_OUTPUTS)
    assert all(r["ok"] for r in meta["parity"]["random"].values())
    with np.load(deploy.inputs_path(path)) as z:
        assert z["random.input.frame"].shape == (4, 16, 16, 3)
        assert z["random.input.past_features"].shape == (4, 2, C)
        assert z["random.input.goal_map"].shape == z["random.reference.frame_map"].shape \
            == (4, h, w, C)
        assert z["random.reference.frame_feature"].shape == (4, C)
        assert "random.input.frames" not in z.files and "random.input.goal_image" not in z.files
    assert main(["check-export", str(path), "repeats=1"]) == 0
    out = capsys.readouterr().out
    assert "frame_map" in out and out.strip().endswith("PASS")
    uncached = json.loads(deploy.metadata_path(artefacts("stablehlo", "fp32")).read_text())
    assert uncached["cache"] == "none" and "feature_width" not in uncached


def _goal_images(seed=7):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (2, 16, 16, 3), dtype=np.uint8)


def _episode(policies, steps=5, seed=7):
    """Each policy's waypoints over one episode of changing frames and goals (the goal image
    changes at step 3), a reset, and two more decisions (the first after the reset
    included)."""
    rng = np.random.default_rng(seed + 1)
    frames = rng.integers(0, 256, (steps + 2, 16, 16, 3), dtype=np.uint8)
    g1, g2 = _goal_images(seed)
    goals = [([3.0, -1.0], g1), ([2.5, 0.5], g1.copy()), ([2.0, 1.0], None),
             (None, g2), ([1.0, 0.2], g2.copy()), (None, None), ([0.5, 0.5], g2)]
    out = [[] for _ in policies]
    for t in range(steps + 2):
        if t == steps:
            for p in policies:
                p.reset()
        gp, gi = goals[t if t < steps else t - steps + 5]            # the last two after it
        for o, p in zip(out, policies, strict=True):
            o.append((p.act(frames[t], gp, gi), p.last["mode_weights"][0]))
    return out


class _Counting:
    """Wraps a runner; records the ``frame`` of each call."""

    def __init__(self, runner):
        self.runner, self.frames = runner, []

    def __call__(self, *args):
        self.frames.append(args[0][0].copy())
        return self.runner(*args)


def test_cached_policy_acts_like_the_uncached_artefact(exported, artefacts):
    """The feature history and cached goal map of a cached artefact give the uncached
    program's actions (an independent path: the CNN on all k+1 frames and the goal image)
    over an episode, from the first call on; a goal image is encoded once, again when it
    changes or after a reset."""
    from s2e_jax.models import inference
    from s2e_jax.restore import load_any

    ref = deploy.Policy.load(artefacts("stablehlo", "fp32"))
    cached = deploy.Policy.load(artefacts("stablehlo", "fp32", "features"))
    assert cached.cache == "features" and ref.cache == "none"
    cached.runner = counting = _Counting(cached.runner)
    for (a, wa), (b, wb) in zip(*_episode([ref, cached]), strict=True):
        np.testing.assert_allclose(b, a, atol=1e-4, rtol=0)
        np.testing.assert_allclose(wb, wa, atol=1e-5, rtol=0)
    assert cached.frames is None and cached.features.shape == (2, C)
    assert (cached.features[0] != cached.features[1]).any()        # two different frames
    # calls: 3 (encode g1, fill, act) + 1 + 1 + 2 (encode g2, act) + 1, reset, 2 (fill, act)
    # + 2 (encode g2 again, act)
    g1, g2 = _goal_images()
    assert len(counting.frames) == 12
    assert sum(np.array_equal(f, g1) for f in counting.frames) == 1
    assert sum(np.array_equal(f, g2) for f in counting.frames) == 2
    params, _, model, _ = load_any(exported[0])
    flax_map = np.asarray(inference.make_frame_maps(model, params)(g2[None]))
    assert cached.goal_map.shape == (1,) + tuple(cached.map_shape)
    np.testing.assert_allclose(cached.goal_map, flax_map, atol=1e-5, rtol=0)
    np.testing.assert_array_equal(cached.goal_image, g2)


def test_cached_export_checks_recorded_inputs_with_flax_features(exported, tmp_path, capsys):
    from s2e_jax.models import inference
    from s2e_jax.restore import load_any

    rng = np.random.default_rng(6)
    rec = tmp_path / "obs.npz"
    frames = rng.integers(0, 256, (2, 3, 16, 16, 3), dtype=np.uint8)
    goal_image = rng.integers(0, 256, (2, 16, 16, 3), dtype=np.uint8)
    np.savez(rec, frames=frames, goal_point=np.array([[4.0, -0.5], [1.0, 2.0]], np.float32),
             goal_image=goal_image)
    out = export_run(ExportConfig(run=exported[0], out=str(tmp_path / "p.stablehlo"),
                                  format="stablehlo", precision="fp16", cache="features",
                                  inputs=str(rec)))
    meta = json.loads(deploy.metadata_path(out).read_text())
    assert set(meta["parity"]) == {"random", "recorded"} and meta["precision"] == "fp16"
    params, _, model, _ = load_any(exported[0])
    maps = inference.make_frame_maps(model, params)
    feats = np.asarray(maps(frames)).mean((-3, -2))                            # [2, 3, C]
    goal_maps = np.asarray(maps(goal_image))
    with np.load(deploy.inputs_path(out)) as z:
        np.testing.assert_array_equal(z["recorded.input.frame"], frames[:, -1])
        np.testing.assert_allclose(z["recorded.input.past_features"], feats[:, :2], atol=1e-6)
        np.testing.assert_allclose(z["recorded.input.goal_map"], goal_maps, atol=1e-6)
        np.testing.assert_allclose(z["recorded.reference.frame_feature"], feats[:, 2],
                                   atol=1e-5)
        assert z["recorded.reference.frame_map"].shape == goal_maps.shape
    assert main(["check-export", str(out), "repeats=1"]) == 0
    assert "recorded" in capsys.readouterr().out


@pytest.mark.skipif(not _have_onnx(), reason="jax2onnx / onnxruntime not installed")
def test_cached_onnx_export_acts_like_the_uncached_artefact(artefacts, capsys):
    path = artefacts("onnx", "fp32", "features")
    assert path.name == "policy-cached.onnx"
    meta = json.loads(deploy.metadata_path(path).read_text())
    assert meta["passed"] and meta["cache"] == "features"
    policy = deploy.Policy.load(path)
    assert [i.name for i in policy.runner.session.get_inputs()] == list(deploy.CACHED_INPUTS)
    assert [o.name for o in policy.runner.session.get_outputs()] == list(deploy.CACHED_OUTPUTS)
    ref = deploy.Policy.load(artefacts("stablehlo", "fp32"))
    for (a, _), (b, _) in zip(*_episode([ref, policy]), strict=True):
        np.testing.assert_allclose(b, a, atol=1e-4, rtol=0)
    assert main(["check-export", str(path), "repeats=1"]) == 0
    assert capsys.readouterr().out.strip().endswith("PASS")


def test_export_rejects_a_bad_cache(exported):
    from s2e_jax.config import ConfigError

    for fmt in ("stablehlo", "onnx", "msgpack"):
        with pytest.raises(ConfigError, match="cache"):
            export_run(ExportConfig(run=exported[0], format=fmt, cache="frames"))
    with pytest.raises(ConfigError, match="cache"):
        export_run(ExportConfig(run=exported[0], cache="features"))          # msgpack


def test_io_names_come_from_the_metadata_and_an_older_cached_artefact_is_refused():
    """check-export replays an artefact with the io names of its own metadata (an older
    cached artefact took goal_image); Policy refuses such an artefact (no goal map shape)."""
    row = lambda n: dict(name=n)
    old = dict(cache="features", feature_width=C,
               inputs=[row(n) for n in ("frame", "past_features", "goal_point", "goal_image",
                                        "goal_mode")],
               outputs=[row(n) for n in deploy.OUTPUTS + ("frame_feature",)],
               model=dict(context=2, image_size=16, horizon=4))
    assert deploy.meta_io_names(old) == (
        ("frame", "past_features", "goal_point", "goal_image", "goal_mode"),
        deploy.OUTPUTS + ("frame_feature",))
    assert deploy.meta_io_names(dict(cache="features")) == deploy.io_names("features")
    assert deploy.meta_io_names({}) == (deploy.INPUTS, deploy.OUTPUTS)
    with pytest.raises(ValueError, match="export it again"):
        deploy.Policy(None, old)
