"""Reactive (social-force) pedestrians: the pure step on hand-built layouts, and the env."""

from __future__ import annotations

import jax
import jax.numpy as jp
import numpy as np
import pytest

from envs import scene
from envs.config import CameraConfig, EnvConfig, SceneConfig

SMALL = SceneConfig(max_box_obstacles=2, max_round_obstacles=2, max_pedestrians=2)
DT = 0.02
R = scene.PED_RADIUS
ROBOT_R = 0.43
FAR = jp.array([100.0, 100.0])


def _layout(pos, vel, on=(True, True)):
    """Two pedestrian slots in a wide open box, no obstacles."""
    lay = scene.sample_layout(jax.random.PRNGKey(0), SMALL, "empty", "train")
    n = len(on)
    return lay.replace(ped_pos=jp.asarray(pos, jp.float32), ped_vel=jp.asarray(vel, jp.float32),
                       ped_lo=jp.full((n, 2), -30.0), ped_hi=jp.full((n, 2), 30.0),
                       ped_on=jp.asarray(on), box_on=jp.zeros(2, bool),
                       round_on=jp.zeros(2, bool))


def _roll(lay, robot_xy, steps, pos=None, vel=None):
    pos = lay.ped_pos if pos is None else pos
    vel = lay.ped_vel if vel is None else vel

    def body(c, _):
        p, v, d = scene.move_pedestrians_reactive(lay, *c, robot_xy, ROBOT_R, DT)
        return (p, v, d), (p, v)

    return jax.jit(lambda c: jax.lax.scan(body, c, None, length=steps))((pos, vel, lay.ped_vel))


def test_head_on_pedestrians_pass():
    lay = _layout([[-4.0, 0.0], [4.0, 0.0]], [[1.2, 0.0], [-1.2, 0.0]])
    (p, v, _), (ps, vs) = _roll(lay, FAR, 500)                       # 10 s
    gap = np.linalg.norm(np.asarray(ps[:, 0] - ps[:, 1]), axis=-1)
    assert gap.min() > 2 * R * 0.8
    assert p[0, 0] > 4.0 and p[1, 0] < -4.0                           # passed each other
    assert v[0, 0] > 0.8 and v[1, 0] < -0.8                           # and keep walking
    assert np.isfinite(np.asarray(ps)).all()


def test_pedestrian_avoids_stopped_robot():
    robot = jp.array([0.0, 0.0])
    lay = _layout([[-5.0, 0.0], [20.0, 20.0]], [[1.5, 0.0], [0.0, 1.0]], on=(True, False))
    (p, _, _), (ps, vs) = _roll(lay, robot, 600)
    d = np.linalg.norm(np.asarray(ps[:, 0] - robot), axis=-1)
    assert d.min() > ROBOT_R + R                                      # never touches the disc
    near = d < ROBOT_R + R + 0.8
    assert near.any()                                                 # it did come close
    speed = np.linalg.norm(np.asarray(vs[:, 0]), axis=-1)
    dev = np.abs(np.asarray(ps[:, 0, 1])).max()
    assert speed[near].min() < 1.5 or dev > 0.3                       # slowed or deviated
    assert p[0, 0] > 2.0                                              # got past it


def test_relaxes_to_desired_velocity():
    des = jp.array([[1.2, 0.0], [0.0, -0.9]])
    lay = _layout([[0.0, 0.0], [10.0, 10.0]], des, on=(False, False))
    rest = jp.zeros((2, 2))
    p, v, d = scene.move_pedestrians_reactive(lay, lay.ped_pos, rest, des, FAR, ROBOT_R, DT)
    np.testing.assert_allclose(v, DT / scene.SOCIAL_FORCE.tau * des, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(p, lay.ped_pos + v * DT, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(d, des)
    # and converges to it over a few tau
    (_, v, _), _ = _roll(lay, FAR, 200, vel=rest)
    np.testing.assert_allclose(v, des, atol=1e-3)


def test_desired_velocity_bounces_like_scripted():
    lay = _layout([[0.0, 0.0], [5.0, 5.0]], [[1.0, 0.0], [0.0, 1.0]], on=(True, False))
    lay = lay.replace(ped_hi=jp.full((2, 2), 0.5))
    (p, _, d), _ = _roll(lay, FAR, 100)                               # 2 s: hits x = 0.5
    assert d[0, 0] == -1.0 and (np.asarray(p) <= 0.5).all()


def test_avoids_obstacles():
    lay = _layout([[-4.0, 0.05], [20.0, 20.0]], [[1.2, 0.0], [0.0, 1.0]], on=(True, False))
    lay = lay.replace(round_pos=jp.array([[0.0, 0.0], [50.0, 50.0]]),
                      round_radius=jp.array([0.3, 0.1]), round_on=jp.array([True, False]),
                      box_pos=jp.array([[4.0, -0.2], [50.0, 50.0]]),
                      box_half=jp.array([[0.4, 0.3, 0.5], [0.3, 0.3, 0.3]]),
                      box_yaw=jp.array([0.3, 0.0]), box_on=jp.array([True, False]))
    _, (ps, _) = _roll(lay, FAR, 600)
    d_round = np.linalg.norm(np.asarray(ps[:, 0]), axis=-1) - 0.3
    d_box, _ = scene._box_away(lay, ps[:, 0])
    assert d_round.min() > 0 and float(d_box[:, 0].min()) > 0
    assert ps[-1, 0, 0] > 5.0


def test_deterministic_and_vmappable():
    lay = _layout([[-1.0, 0.1], [1.0, 0.0]], [[1.0, 0.0], [-1.0, 0.0]])
    robot = jp.array([0.0, 1.0])
    f = jax.jit(lambda p, v: scene.move_pedestrians_reactive(lay, p, v, lay.ped_vel, robot,
                                                             ROBOT_R, DT))
    a, b = f(lay.ped_pos, lay.ped_vel), f(lay.ped_pos, lay.ped_vel)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    batch = jax.vmap(lambda p: f(p, lay.ped_vel))(jp.stack([lay.ped_pos] * 3))
    np.testing.assert_array_equal(batch[0][1], a[0])


@pytest.mark.slow
def test_env_reactive_resets_and_steps():
    from envs.sidewalk import SidewalkEnv

    tiny = SceneConfig(max_box_obstacles=3, max_round_obstacles=3, max_pedestrians=2,
                       obstacles_min=1, obstacles_max=6, pedestrians_min=1, pedestrians_max=2,
                       pedestrians="reactive")
    env = SidewalkEnv(EnvConfig(task="pedestrian", scene=tiny,
                                camera=CameraConfig(height=16, width=16, history=2)))
    s = jax.jit(env.reset)(jax.random.PRNGKey(3))
    assert "ped_des" in s.info
    step = jax.jit(env.step)
    s1 = step(s, jp.zeros((env.cfg.horizon, 2)))
    s2 = step(s1, jp.zeros((env.cfg.horizon, 2)))
    assert np.isfinite(np.asarray(s2.info["ped_pos"])).all()
    on = np.asarray(s.info["layout"].ped_on)
    assert on.any()
    moved = np.linalg.norm(np.asarray(s2.info["ped_pos"] - s.info["ped_pos"]), axis=-1)
    assert (moved[on] > 0.1).all()


def test_navbench_reactive_version():
    from s2e_jax import config as C
    from s2e_jax import evaluate

    cfg = C.apply_overrides(evaluate.EvalConfig(), ["bench.pedestrians=reactive"])
    assert evaluate.suite_name(cfg.bench) == "navbench-mjx-v1-reactive"
    assert evaluate.suite_name(evaluate.NavBenchConfig()) == evaluate.VERSION
    assert evaluate.bench_env(pedestrians="reactive").scene.pedestrians == "reactive"
    assert evaluate.bench_env().scene == SceneConfig()          # the pinned suite's env
    env = C.apply_overrides(EnvConfig(), ["scene.pedestrians=reactive"])
    assert env.scene.pedestrians == "reactive" and EnvConfig().scene.pedestrians == "scripted"
    with pytest.raises(C.ConfigError):
        C.apply_overrides(EnvConfig(), ["scene.pedestrians=zombie"])
