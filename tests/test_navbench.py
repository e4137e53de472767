"""NavBench-MJX: metric definitions on hand-made trajectories, the pinned held-out suite,
its separation from training, and ``s2e eval`` end to end at a tiny size."""

import dataclasses
import json
import math

import jax
import jax.numpy as jp
import numpy as np
import pytest

from envs import metrics, scene
from envs.config import TASKS, EnvConfig
from envs.sidewalk import SidewalkEnv
from s2e_jax import evaluate
from s2e_jax.config import ConfigError

# a straight 10 m route along +x, the goal at (10, 0)
PATH = np.stack([np.linspace(0, 10, 11), np.zeros(11)], -1)


def _score(xy, hits):
    return {k.split("/")[1]: float(v) for k, v in
            metrics.score(PATH, np.asarray(xy, np.float32), np.asarray(hits)).items()}


def test_route_completion_is_the_furthest_projection():
    # forward to x=6 (with a 1 m lateral excursion), then back to x=2: RC = 6 / 10
    xy = [[0, 0], [2, 1], [4, 1], [6, 0], [4, 0], [2, 0]]
    m = _score(xy, [False] * 5)
    assert m["route_completion"] == pytest.approx(0.6)
    assert m["success"] == 0.0 and m["spl"] == 0.0 and m["collisions"] == 0.0


def test_collisions_count_separate_contacts():
    # contact flags 0 1 1 0 1 0 1 1: three separate contacts
    xy = [[0.5 * i, 0] for i in range(9)]
    m = _score(xy, [0, 1, 1, 0, 1, 0, 1, 1])
    assert m["collisions"] == 3.0


def test_success_needs_fewer_than_three_collisions_and_spl_uses_the_travelled_distance():
    # a detour: (0,0) -> (5,3) -> (10,0) travels 2 * sqrt(34) m; arrival within 1 m
    xy = [[0, 0], [5, 3], [9.5, 0]]
    m = _score(xy, [0, 0])
    travelled = math.sqrt(34) + math.sqrt(4.5**2 + 9)
    assert m["success"] == 1.0
    assert m["route_completion"] == pytest.approx(0.95)
    assert m["spl"] == pytest.approx(10 / travelled, rel=1e-5)
    # two contacts: still a success; three: not
    assert _score([[0, 0], [3, 0], [6, 0], [9.5, 0]], [1, 0, 1])["success"] == 1.0
    three = _score([[0, 0], [2, 0], [4, 0], [6, 0], [8, 0], [9.5, 0]], [1, 0, 1, 0, 1])
    assert three["collisions"] == 3.0 and three["success"] == 0.0 and three["spl"] == 0.0


def test_steps_after_arrival_are_ignored_and_straight_spl_is_one():
    m = _score([[0, 0], [5, 0], [9.2, 0], [15, 0], [15, 5]], [0, 0, 1, 1])
    assert m["success"] == 1.0 and m["collisions"] == 0.0
    assert m["spl"] == pytest.approx(1.0)        # travelled 9.2 m < path length 10 m


def test_wilson_interval_by_hand():
    lo, hi = evaluate.wilson(0, 2)
    assert lo == 0.0 and hi == pytest.approx(1.96**2 / (2 + 1.96**2), rel=1e-6)
    lo, hi = evaluate.wilson(5, 10)                      # symmetric around 0.5
    assert lo + hi == pytest.approx(1.0)
    half = 1.96 * math.sqrt(0.25 / 10 + 1.96**2 / 400) / (1 + 1.96**2 / 10)
    assert hi - 0.5 == pytest.approx(half)
    s = evaluate.summarize({"success": np.array([1.0, 0, 1, 1]), "route_completion":
                            np.array([1.0, 0.5, 1, 1]), "collisions": np.zeros(4),
                            "spl": np.array([0.5, 0, 1, 1]), "fell": np.array([0.0, 0, 0, 1])})
    assert s["success"]["mean"] == 0.75 and s["collisions"]["hi"] == 0.0
    # the fall rate, a proportion like SR, gets the Wilson interval of 1 in 4
    lo, hi = evaluate.wilson(1, 4)
    assert (s["fell"]["mean"], s["fell"]["lo"], s["fell"]["hi"]) == (0.25, lo, hi)
    assert 0.0 < lo < 0.25 < hi < 1.0
    half = 1.96 * np.std([1, 0.5, 1, 1], ddof=1) / 2
    assert s["route_completion"]["lo"] == pytest.approx(0.875 - half)
    assert s["route_completion"]["hi"] == 1.0                      # clipped to the range


@pytest.fixture(scope="module")
def suite_layouts():
    bench = evaluate.NavBenchConfig()
    eps = evaluate.suite(bench)
    return eps, jax.device_get(evaluate.layouts(evaluate.bench_env(), eps))


def test_suite_matches_its_pinned_version(suite_layouts):
    eps, _ = suite_layouts
    pin = json.loads(evaluate.pin_path().read_text())
    assert pin["suite"] == evaluate.VERSION and pin["root_seed"] == evaluate.ROOT_SEED
    now = evaluate.fingerprint(evaluate.bench_env(), eps)
    assert len(now) == len(pin["episodes"]) == 26 * 4 * 4
    for a, b in zip(now, pin["episodes"], strict=True):
        assert {k: v for k, v in a.items() if k != "path_len"} == \
            {k: v for k, v in b.items() if k != "path_len"}, "scene generator changed the suite"
        assert abs(a["path_len"] - b["path_len"]) < 0.011


def test_tasks_of_a_route_share_street_route_and_placements(suite_layouts):
    eps, lay = suite_layouts
    assert (eps["task"][:4] == np.arange(4)).all() and (eps["scene"][:4] == 0).all()
    for i in range(0, 64, 4):                          # one (scene, route) per 4 episodes
        e, o, p, b = (jax.tree.map(lambda a, j=j: a[j], lay) for j in range(i, i + 4))
        for x in (o, p, b):
            np.testing.assert_array_equal(x.path, e.path)
            np.testing.assert_array_equal(x.walk_hi, e.walk_hi)
            np.testing.assert_array_equal(x.palette.sidewalk, e.palette.sidewalk)
        assert not e.box_on.any() and not e.round_on.any() and not e.ped_on.any()
        assert not o.ped_on.any() and not p.box_on.any() and not p.round_on.any()
        np.testing.assert_array_equal(o.box_on, b.box_on)
        np.testing.assert_array_equal(o.box_pos, b.box_pos)
        np.testing.assert_array_equal(p.ped_on, b.ped_on)
    # different routes of one scene differ; one street per scene
    np.testing.assert_array_equal(lay.walk_hi[0], lay.walk_hi[4])
    assert not np.allclose(lay.start[0], lay.start[4])
    assert (lay.box_on.sum(-1) + lay.round_on.sum(-1))[1::4].mean() > 5   # obstacle task


def test_suite_is_held_out_never_training(suite_layouts):
    eps, lay = suite_layouts
    # 1. every suite street has a held-out paving colour; training draws grey concrete of
    #    [0.66, 0.65, 0.62] +- 0.06 per channel (envs/scene.py), a box no suite street is in
    lo, hi = np.array([0.60, 0.59, 0.56]) - 1e-4, np.array([0.72, 0.71, 0.68]) + 1e-4
    in_train_box = lambda c: ((c >= lo) & (c <= hi)).all(-1)
    assert not in_train_box(lay.palette.sidewalk).any()
    from envs import scene

    train = jax.device_get(jax.vmap(lambda k: scene._palette(k, "train").sidewalk)(
        jax.random.split(jax.random.PRNGKey(0), 256)))
    assert in_train_box(train).all()
    # 1b. wide train styles (scene.train_styles=wide) keep STYLE_MARGIN (L-inf) from every
    #     held-out centre; the suite's colours lie within their noise (< margin) of one
    wide = jax.device_get(jax.vmap(lambda k: scene._palette(k, "train", "wide"))(
        jax.random.split(jax.random.PRNGKey(1), 1024)))
    for surface, colours in (("sidewalk", wide.sidewalk), ("facade", wide.facade),
                             ("grass", wide.grass), ("road", wide.road)):
        centres = np.array(scene.HELDOUT_COLOURS[surface][:-1])
        gap = np.abs(colours[..., None, :] - centres).max(-1).min(-1)
        assert gap.min() >= scene.STYLE_MARGIN - 1e-5, surface
    suite_gap = np.abs(lay.palette.sidewalk[:, None] - np.array(
        scene.HELDOUT_COLOURS["sidewalk"][:2])).max(-1).min(-1)
    assert suite_gap.max() <= scene.HELDOUT_COLOURS["sidewalk"][2] + 1e-5
    assert wide.sidewalk.std(0).min() > 3 * train.std(0).max()          # a wider spread
    assert (wide.tile >= 0.6).all() and 0.7 <= wide.light.min() <= wide.light.max() <= 1.3
    # 2. the suite's keys come from a root no training path uses
    keys = {tuple(k) for k in np.asarray(eps["scene_key"])} | {
        tuple(k) for k in np.asarray(eps["route_key"])}
    for seed in range(4):   # collect: fold_in(fold_in(seed, task), batch); finetune: seed + 1
        for t in range(4):
            for b in range(4):
                k = jax.random.split(jax.random.fold_in(jax.random.fold_in(
                    jax.random.PRNGKey(seed), t), b), 64)
                assert not keys & {tuple(x) for x in np.asarray(k)}
        k = jax.random.split(jax.random.split(jax.random.PRNGKey(seed + 1))[1], 64)
        assert not keys & {tuple(x) for x in np.asarray(k)}
    # 3. training refuses the held-out split
    from s2e_jax import finetune

    bad = finetune.presets()["tiny"]
    bad = type(bad)(**{**bad.__dict__, "env": EnvConfig(split="heldout")})
    with pytest.raises(ConfigError, match="held-out"):
        finetune.Setup(bad)


@pytest.mark.slow
def test_train_style_diagnostic_keeps_the_seeds_and_says_so(tmp_path):
    """``bench.split=train``: the suite's episode keys with the train styles (a diagnostic of
    in-distribution success), labelled as not the benchmark in every output."""
    bench = evaluate.NavBenchConfig(scenes=2, routes=1, steps=8, split="train")
    eps = evaluate.suite(bench, ("empty",))
    lay = evaluate.layouts(evaluate.bench_env(split="train"), eps)
    held = evaluate.layouts(evaluate.bench_env(), eps)
    c = np.asarray(lay.palette.sidewalk)     # training's grey concrete box (envs/scene.py)
    assert ((c >= np.array([0.60, 0.59, 0.56]) - 1e-4) & (c <= np.array([0.72, 0.71, 0.68])
                                                          + 1e-4)).all()
    assert not np.allclose(c, np.asarray(held.palette.sidewalk))
    cfg = evaluate.presets()["tiny"]
    cfg = type(cfg)(**{**cfg.__dict__, "out_dir": str(tmp_path), "bench": bench,
                       "tasks": ("empty",), "references": ("straight",), "plots_per_task": 0})
    evaluate.run(cfg)
    (run,) = tmp_path.iterdir()
    assert "train-style (not the benchmark's held-out) scenes" in (run / "results.md").read_text()
    label = f"{evaluate.VERSION} (train styles)"
    assert json.loads((run / "results.json").read_text())["suite"] == label
    assert {json.loads(x)["suite"] for x in (run / "episodes.jsonl").open()} == {label}


@pytest.fixture(scope="module")
def styled_layouts():
    """The layouts of 10 train scenes (task ``both``) in the narrow and the wide train styles
    (one compile each)."""
    eps = evaluate.suite(evaluate.NavBenchConfig(scenes=10, routes=1), ("both",))
    return {s: evaluate.layouts(evaluate.bench_env(split="train", train_styles=s), eps)
            for s in ("narrow", "wide")}


def test_wide_train_styles_keep_the_layouts_and_change_the_palettes(styled_layouts):
    """``bench.train_styles=wide``: the same streets, routes and obstacles as the narrow train
    styles, painted from the wide palettes (colours outside training's grey concrete box,
    light gains other than 1), named as such; with the held-out split it is refused."""
    wide, narrow = styled_layouts["wide"], styled_layouts["narrow"]
    for f in ("start", "goal", "box_pos", "box_on", "round_pos", "ped_pos", "walk_hi"):
        # two programs: equal up to XLA's float rounding
        np.testing.assert_allclose(np.asarray(getattr(wide, f)), np.asarray(getattr(narrow, f)),
                                   atol=1e-4, err_msg=f)
    c = np.asarray(wide.palette.sidewalk)
    in_box = ((c >= np.array([0.60, 0.59, 0.56]) - 1e-4)
              & (c <= np.array([0.72, 0.71, 0.68]) + 1e-4)).all(-1)
    assert not in_box.all()
    assert not np.allclose(np.asarray(wide.palette.light), 1.0)
    bench = evaluate.NavBenchConfig(scenes=3, routes=1, split="train", train_styles="wide")
    assert evaluate.suite_name(bench) == f"{evaluate.VERSION} (wide train styles)"
    cfg = evaluate.presets()["tiny"]
    bad = dataclasses.replace(cfg, bench=dataclasses.replace(bench, split="heldout"))
    with pytest.raises(ConfigError, match="bench.split=train"):
        evaluate.check(bad)


def test_mixed_train_styles_paint_each_world_narrow_or_wide():
    """``train_styles=mixed``: every world's palette is exactly its narrow or its wide one
    (drawn from the same key), and over 40 worlds both occur."""
    keys = jax.random.split(jax.random.PRNGKey(0), 40)
    side = {s: np.asarray(jax.jit(jax.vmap(lambda k, s=s: scene._palette(k, "train", s)))(
        keys).sidewalk) for s in ("narrow", "wide", "mixed")}
    is_wide = np.isclose(side["mixed"], side["wide"], atol=1e-5).all(-1)
    is_narrow = np.isclose(side["mixed"], side["narrow"], atol=1e-5).all(-1)
    assert (is_wide | is_narrow).all()
    assert 0 < is_wide.sum() < len(is_wide)
    bench = evaluate.NavBenchConfig(split="train", train_styles="mixed")
    assert evaluate.suite_name(bench) == f"{evaluate.VERSION} (mixed train styles)"


@pytest.mark.slow
def test_an_episode_does_not_depend_on_the_tasks_run_beside_it(tmp_path):
    """``tasks=both`` alone gives the ``both`` episodes of ``tasks=empty,both`` bit for bit:
    the chunk's shape is the suite's, not the selection's (a 2-world program instead of a
    4-world one rounds differently, and the closed loop carries the difference on)."""
    cfg = evaluate.presets()["tiny"]
    lines = {}
    for tasks in (("empty", "both"), ("both",)):
        out = tmp_path / "-".join(tasks)
        evaluate.run(dataclasses.replace(cfg, out_dir=str(out), tasks=tasks,
                                         references=("expert",), plots_per_task=0))
        (run,) = out.iterdir()
        lines[tasks] = [json.loads(x) for x in (run / "episodes.jsonl").open()]
    both = [x for x in lines[("empty", "both")] if x["task"] == "both"]
    assert len(both) == 2 and both == lines[("both",)]
    assert evaluate.chunk_width(cfg) == 4 == cfg.batch


@pytest.mark.slow
def test_reset_to_builds_the_suite_episode():
    env = SidewalkEnv(evaluate.bench_env(image_size=16, history=2))
    eps = evaluate.suite(evaluate.NavBenchConfig(scenes=1, routes=1))
    st = jax.jit(jax.vmap(env.reset_to))(eps["scene_key"], eps["route_key"], eps["task"],
                                         eps["rng"])
    assert st.obs["frames"].shape == (4, 3, 16, 16, 3)
    lay = st.info["layout"]
    np.testing.assert_allclose(st.info["progress"], 0.0)
    assert int(lay.ped_on[3].sum()) > 0 and int(lay.ped_on[0].sum()) == 0
    # same start for every task, and a task index out of range is no task of the suite
    np.testing.assert_array_equal(lay.start[0], lay.start[3])
    assert TASKS[int(eps["task"][3])] == "both"


def test_config_errors_name_the_key(tmp_path):
    cfg = evaluate.presets()["tiny"]
    for key, value, match in [("tasks", ("flying",), "tasks: unknown task"),
                              ("robots", ("hovercraft",), "robots: unknown robot"),
                              ("references", ("oracle",), "references: unknown"),
                              ("speed", 0.0, "speed: must be finite and > 0"),
                              ("speed", math.nan, "speed: must be finite and > 0")]:
        with pytest.raises(ConfigError, match=match):
            evaluate.check(type(cfg)(**{**cfg.__dict__, key: value}))
    with pytest.raises(ConfigError, match="does not exist"):
        evaluate.policy_entries((str(tmp_path / "missing.msgpack"),))
    f = tmp_path / "p.msgpack"
    f.write_bytes(b"x")
    with pytest.raises(ConfigError, match="taken"):
        evaluate.policy_entries((f"a={f}", f"a={f}"))
    assert evaluate.policy_entries((f"bc={f}", str(f))) == [("bc", str(f)),
                                                           (tmp_path.name, str(f))]
    # an unreadable policy is refused before the run folder exists
    from s2e_jax.checkpoint import CheckpointError

    out = tmp_path / "runs"
    with pytest.raises(CheckpointError, match="p.msgpack"):
        evaluate.run(dataclasses.replace(cfg, policy=(str(f),), out_dir=str(out)))
    assert not out.exists()


def test_speed_scales_the_waypoints_handed_to_the_tracker():
    """``EvalConfig.speed`` (a diagnostic): the controller hands the tracker the policy's
    waypoints x speed, for a stateless and a feature-cached policy alike; under the PD
    controller that is the forward speed x speed at the same turn rate."""
    import types

    from envs.sidewalk import pd_control
    from s2e_jax.models.config import named
    from s2e_jax.models.inference import env_controller

    model = named("tiny")
    env_cfg = evaluate.bench_env("wheeled", model.image_size, model.context, model.horizon)
    wp = jp.array([[0.4, 0.1], [0.8, 0.3]])
    state = types.SimpleNamespace(obs={"goal_point": jp.zeros(2)},
                                  info={"rng": jax.random.PRNGKey(0), "steps": jp.int32(0)})
    stateless = lambda obs, rng: wp[None]                         # noqa: E731
    cached = (lambda obs: {"c": jp.zeros((1, 3))},
              lambda obs, cache, rng: (wp[None], cache))
    for speed in (1.0, 0.5):
        a = env_controller(stateless, env_cfg, model, speed).act(None, state, None)
        b, _ = env_controller(cached, env_cfg, model, speed).act(None, state, {"c": jp.zeros(3)})
        np.testing.assert_array_equal(a, wp * speed)
        np.testing.assert_array_equal(b, wp * speed)
    v1, w1 = pd_control(wp, 0, 0.2, 10.0, 10.0)
    v2, w2 = pd_control(wp * 0.5, 0, 0.2, 10.0, 10.0)
    assert float(v2) == pytest.approx(0.5 * float(v1)) and float(w2) == pytest.approx(float(w1))
    assert "waypoints x 0.5" in evaluate.speed_note(0.5) and evaluate.speed_note(1.0) == ""


@pytest.mark.slow
def test_eval_end_to_end_with_an_exported_policy(tmp_path):
    from s2e_jax.checkpoint import export_policy
    from s2e_jax.config import to_dict
    from s2e_jax.models.config import named
    from s2e_jax.models.policy import S2EPolicy
    from s2e_jax.pretrain import dummy_obs
    from s2e_jax.restore import default_anchors

    model = named("tiny")
    anchors = jp.asarray(default_anchors(model.num_anchors, model.horizon))
    params = jax.jit(S2EPolicy(model).init)(jax.random.PRNGKey(0), dummy_obs(model), anchors,
                                            jp.array([3]))["params"]
    policy = export_policy(tmp_path / "bc.msgpack", {"params": params, "anchors": anchors},
                           {"kind": "bc", "spacing": 0.25, "model": to_dict(model)})
    cfg = evaluate.presets()["tiny"]
    cfg = type(cfg)(**{**cfg.__dict__, "out_dir": str(tmp_path / "runs"),
                       "policy": (f"bc={policy}",), "references": ("straight",)})
    results = evaluate.run(cfg)
    assert set(results) == {"bc", "straight"}
    (run,) = (tmp_path / "runs").iterdir()
    lines = [json.loads(x) for x in (run / "episodes.jsonl").read_text().splitlines()]
    assert len(lines) == 2 * 2 * 2                   # 2 controllers x 2 scenes x 2 tasks
    assert {x["task"] for x in lines} == {"empty", "both"}
    for x in lines:
        assert 0.0 <= x["route_completion"] <= 1.0 and x["steps"] <= 8
    csv = (run / "results.csv").read_text().splitlines()
    assert csv[0].startswith("controller,robot,task,metric,mean,lo,hi,n")
    assert len(csv) == 1 + 2 * 2 * 5                 # SR, RC, CT, SPL, falls
    md = (run / "results.md").read_text()
    assert "| bc | 2 |" in md and "### overview" in md
    assert (run / "sr.png").stat().st_size > 0
    assert len(list((run / "topdown").glob("*.png"))) == 4
    # the per-task summary is the mean of the per-episode lines
    sr = np.mean([x["route_completion"] for x in lines
                  if x["controller"] == "bc" and x["task"] == "both"])
    assert results["bc"]["wheeled"]["both"]["route_completion"]["mean"] == pytest.approx(sr)


@pytest.mark.slow
def test_sampled_actions_are_reproducible_draws(exported):
    """``sample=True``: the episodes differ from the most-likely ones, and the same episode
    rng gives the same draws (a rerun of the suite repeats them exactly); both ways run one
    compiled suite program (``sample`` is its argument)."""
    import dataclasses

    cfg = evaluate.presets()["tiny"]
    episodes = evaluate.suite(cfg.bench, cfg.tasks)
    det, _ = evaluate.load_driver(exported[0], "wheeled", "both", 0.0)
    drawn = dataclasses.replace(det, sample=True)
    run = lambda d: evaluate.run_suite(d, episodes, cfg.bench.steps, cfg.batch, record=True)[1]
    xy_det, xy_a, xy_b = (run(d)["xy"] for d in (det, drawn, drawn))
    np.testing.assert_array_equal(xy_a, xy_b)
    assert np.abs(xy_a - xy_det).max() > 1e-3
    fn = evaluate._suite_fn(dataclasses.replace(det, weights=None), cfg.bench.steps, True)
    assert fn._cache_size() == 1


@pytest.mark.slow
def test_feature_cache_gives_the_stateless_policy_episodes(exported):
    """The eval controllers carry the past frames' features (one CNN image per step): the
    suite's trajectories equal those of the policy that re-encodes all k + 2 images, for a
    BC policy and for a RAM policy whose RAM branches, std head and critic are not zero
    (sampled actions, so the draw's key path is covered too)."""
    import dataclasses

    from s2e_jax.models.rl import RLPolicy, from_pretrained
    from s2e_jax.pretrain import dummy_obs

    cfg = evaluate.presets()["tiny"]
    episodes = evaluate.suite(cfg.bench, cfg.tasks)
    bc, _ = evaluate.load_driver(exported[0], "wheeled", "both", 0.0)
    w = bc.weights
    rl = RLPolicy(bc.model).init(jax.random.PRNGKey(1), dummy_obs(bc.model), jp.array([3]),
                                 w["anchors"])
    rl = from_pretrained(rl["params"], w["params"])
    leaves, tree = jax.tree.flatten(rl)
    keys = jax.random.split(jax.random.PRNGKey(2), len(leaves))
    rl = jax.tree.unflatten(tree, [x + 0.05 * jax.random.normal(k, x.shape)
                                   for x, k in zip(leaves, keys, strict=True)])
    rl_driver = dataclasses.replace(bc, kind="rl", sample=True,
                                    weights={"params": rl, "anchors": w["anchors"]})
    for d in (bc, rl_driver):
        t_c, t_f = (evaluate.run_suite(dataclasses.replace(d, cache=c), episodes,
                                       cfg.bench.steps, cfg.batch, record=True)[1]
                    for c in (True, False))
        np.testing.assert_allclose(t_c["xy"], t_f["xy"], atol=1e-4)
        assert np.abs(t_c["xy"][-1] - t_c["xy"][0]).max() > 1e-2      # the robots moved


def test_push_out_hand_case():
    from envs import scene

    c = jp.array([[0.50, 0.50, 0.50], [0.45, 0.50, 0.50], [0.80, 0.50, 0.50]])
    out = np.asarray(scene.push_out(c, (0.45, 0.50, 0.50), 0.1))
    np.testing.assert_allclose(out[0], [0.55, 0.50, 0.50], atol=1e-6)   # radially, onto the box
    np.testing.assert_allclose(out[1], [0.55, 0.60, 0.60], atol=1e-6)   # the centre: along +1
    np.testing.assert_allclose(out[2], [0.80, 0.50, 0.50])             # outside: unchanged


def test_eval_asks_for_deterministic_gpu_kernels_before_the_backend_starts():
    """In a fresh process: resolving `s2e eval`'s config and importing the env stack start no
    backend, so the flag lands in XLA_FLAGS; a flag the user gave is kept; off leaves it; in
    this (started, CPU) process it is too late and says so without touching XLA_FLAGS."""
    import os
    import subprocess
    import sys
    code = (
        "import os\n"
        "from s2e_jax import cli, evaluate\n"
        "cmd = next(c for c in cli.COMMANDS if c.name == 'eval')\n"
        "cfg = cli.resolve_config(cmd, None, None, ['--policy', 'x.msgpack'], prog='s2e eval')\n"
        "evaluate.check(cfg)\n"
        "print(evaluate.deterministic_gpu(False), os.environ.get('XLA_FLAGS', ''))\n"
        "print(evaluate.deterministic_gpu(cfg.deterministic), os.environ['XLA_FLAGS'])\n"
        "print(evaluate.deterministic_gpu(True), os.environ['XLA_FLAGS'])\n")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["XLA_FLAGS"] = "--xla_cpu_enable_fast_math=false"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "off --xla_cpu_enable_fast_math=false"
    assert lines[1] == ("set --xla_cpu_enable_fast_math=false "
                        "--xla_gpu_deterministic_ops=true")
    assert lines[2].startswith("given ")
    jp.ones(1).block_until_ready()              # this process's backend runs
    before = os.environ.get("XLA_FLAGS")
    if "xla_gpu_deterministic_ops" not in (before or ""):
        assert evaluate.deterministic_gpu(True) == "late"
        assert os.environ.get("XLA_FLAGS") == before
