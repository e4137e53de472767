"""Route goals (``EnvConfig.route_goals``, NavBench-MJX ``bench.goals=route``): the planner's
waypoints by hand, the switch along the path, what the env shows, and the eval feature cache
when the goal image changes within an episode."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jp
import numpy as np
import pytest

from envs import scene
from envs.config import CameraConfig, EnvConfig, SceneConfig
from envs.sidewalk import SidewalkEnv, yaw_rotate

TINY = EnvConfig(task="empty", mode="eval", route_goals=True,
                 scene=SceneConfig(max_box_obstacles=2, max_round_obstacles=2,
                                   max_pedestrians=1),
                 camera=CameraConfig(height=16, width=16, history=2))


def _route(layout, start, goal, cross_x, crossing):
    """``layout`` with a hand-made route: start -> (cross_x, y_start) -> (cross_x, y_goal) ->
    goal when ``crossing``, else the straight line."""
    start, goal = jp.asarray(start, jp.float32), jp.asarray(goal, jp.float32)
    if crossing:
        poly = jp.stack([start, jp.array([cross_x, start[1]]), jp.array([cross_x, goal[1]]),
                         goal])
    else:
        poly = jp.stack([start, goal])
    path, path_len = scene._resample(poly, layout.path.shape[0])
    d0, d1 = path[1] - path[0], path[-1] - path[-2]
    return layout.replace(start=start, goal=goal, cross_x=jp.asarray(cross_x, jp.float32),
                          path=path, path_len=path_len, start_yaw=jp.arctan2(d0[1], d0[0]),
                          goal_yaw=jp.arctan2(d1[1], d1[0]))


@pytest.fixture(scope="module")
def base_layout():
    return scene.sample_layout(jax.random.PRNGKey(0), TINY.scene, "empty", "heldout")


def test_route_waypoints_by_hand(base_layout):
    # crossing: legs of 14 m (east), 11 m (south), 12 m (east): turns at s = 14 and 25
    lay = _route(base_layout, (-4.0, 5.0), (22.0, -6.0), 10.0, True)
    points, yaws, s = scene.route_waypoints(lay)
    np.testing.assert_allclose(points, [[10, 5], [10, -6], [22, -6]], atol=1e-5)
    np.testing.assert_allclose(yaws, [0.0, -math.pi / 2, 0.0], atol=1e-6)
    np.testing.assert_allclose(s, [14.0, 25.0, 37.0], atol=1e-4)
    # along one sidewalk: no turn, the goal three times, at the path's end
    lay = _route(base_layout, (0.0, 3.0), (12.0, 4.0), 10.0, False)
    points, yaws, s = scene.route_waypoints(lay)
    np.testing.assert_allclose(points, [[12, 4]] * 3, atol=1e-6)
    np.testing.assert_allclose(yaws, [math.atan2(1.0, 12.0)] * 3, atol=1e-6)
    np.testing.assert_allclose(s, [math.hypot(12.0, 1.0)] * 3, atol=1e-4)


@pytest.mark.parametrize("xy, want", [
    ((-4.0, 5.0), 0), ((8.5, 5.0), 0),       # more than 1 m before the first turn
    ((9.5, 5.0), 1), ((10.0, 0.0), 1),       # within reach of it, then on the crosswalk
    ((10.0, -5.5), 2), ((20.0, -6.0), 2),    # off the crosswalk: the goal
    ((-30.0, 5.0), 0), ((30.0, -6.0), 2)])   # behind the start, past the goal
def test_route_target_switches_within_reach_of_a_turn(base_layout, xy, want):
    lay = _route(base_layout, (-4.0, 5.0), (22.0, -6.0), 10.0, True)
    assert int(scene.route_target(lay, jp.asarray(xy), 1.0)) == want


@pytest.mark.slow   # an env / export compile of its own: the full suite runs it
def test_route_goals_env_shows_the_next_waypoint_and_its_image(base_layout):
    """At the start of a crossing route the env shows the first turn (point and image); a
    robot starting just before that turn sees the second; the goal's image is the image a
    final-goal env shows."""
    env = SidewalkEnv(TINY)
    final = SidewalkEnv(dataclasses.replace(TINY, route_goals=False))
    reset, reset_final = jax.jit(env.reset_layout), jax.jit(final.reset_layout)
    key = jax.random.PRNGKey(1)
    lay = _route(base_layout, (-4.0, 5.0), (22.0, -6.0), 10.0, True)
    s0, f0 = reset(lay, key), reset_final(lay, key)
    assert s0.info["goal_images"].shape == (3, 16, 16, 3)
    np.testing.assert_allclose(s0.obs["goal_point"], yaw_rotate(
        jp.array([10.0, 5.0]) - lay.start, -lay.start_yaw), atol=1e-5)
    np.testing.assert_allclose(f0.obs["goal_point"], yaw_rotate(
        lay.goal - lay.start, -lay.start_yaw), atol=1e-5)
    np.testing.assert_array_equal(s0.obs["goal_image"], s0.info["goal_images"][0])
    np.testing.assert_array_equal(s0.info["goal_images"][2], f0.obs["goal_image"])
    images = np.asarray(s0.info["goal_images"], np.float32)
    assert np.abs(images[0] - images[1]).mean() > 1.0      # the views differ
    near = _route(base_layout, (9.4, 5.0), (22.0, -6.0), 10.0, True)
    s1 = reset(near, key)
    np.testing.assert_allclose(s1.obs["goal_point"], yaw_rotate(
        jp.array([10.0, -6.0]) - near.start, -near.start_yaw), atol=1e-5)
    np.testing.assert_array_equal(s1.obs["goal_image"], s1.info["goal_images"][1])
    # a step keeps showing the target of the robot's new position
    s2 = jax.jit(env.step)(s1, jp.zeros((TINY.horizon, 2)))
    np.testing.assert_array_equal(s2.obs["goal_image"], s1.info["goal_images"][1])
    assert s2.info["goal_images"].shape == (3, 16, 16, 3)


@pytest.mark.slow   # an env / export compile of its own: the full suite runs it
def test_cached_policy_follows_a_goal_image_that_changes(exported):
    """``make_cached_policy(goal_changes=True)`` acts as the stateless policy over a frame
    stream whose goal image and point change mid-episode; the cache of a fixed goal does
    not (so the check can fail)."""
    from s2e_jax.models import inference
    from s2e_jax.restore import load_any

    params, anchors, cfg, header = load_any(str(exported[0]))
    k, s = cfg.context, cfg.image_size
    rng = np.random.default_rng(0)
    stream = rng.integers(0, 256, (k + 4, 2, s, s, 3), dtype=np.uint8)     # [t, B, ...]
    goals = rng.integers(0, 256, (2, 2, s, s, 3), dtype=np.uint8)
    kw = dict(spacing=header["spacing"], goal="both")
    stateless = jax.jit(inference.make_policy(cfg, params, anchors, **kw))
    outs = {}
    for changes in (True, False):
        start, step = inference.make_cached_policy(cfg, params, anchors, goal_changes=changes,
                                                   **kw)
        step = jax.jit(step)
        cache, got, want = None, [], []
        for t in range(4):
            g = 0 if t < 2 else 1                       # the goal changes at step 2
            obs = dict(frames=jp.asarray(np.moveaxis(stream[t:t + k + 1], 0, 1)),
                       goal_image=jp.asarray(goals[g]),
                       goal_point=jp.asarray([[4.0, 1.0], [6.0, -2.0]][g]) * jp.ones((2, 1)))
            if cache is None:
                cache = start(obs)
            wp, cache = step(obs, cache, jax.random.PRNGKey(t))
            got.append(np.asarray(wp))
            want.append(np.asarray(stateless(obs, jax.random.PRNGKey(t))))
        outs[changes] = (np.stack(got), np.stack(want))
    got, want = outs[True]
    np.testing.assert_allclose(got, want, atol=1e-4)
    got, want = outs[False]
    np.testing.assert_allclose(got[:2], want[:2], atol=1e-4)
    assert np.abs(got[2:] - want[2:]).max() > 1e-4
