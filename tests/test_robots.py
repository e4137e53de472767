"""Quadruped and humanoid robots (locomotion abstracted as a planar velocity-tracking base):
the MJCF loads, the camera sits at the robot's height, the trunk follows the waypoint
controller's command with the first-order lag and force limit of its servos (checked
against a numpy integration of that ODE), and the collision hull ends an episode."""

from __future__ import annotations

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest

from envs.config import CameraConfig, EnvConfig
from envs.robots import ROBOTS, make_robot
from envs.sidewalk import SidewalkEnv, pd_control
from tests.test_envs import TINY_SCENE

pytestmark = pytest.mark.slow   # job-level: `make test-fast` skips this file

ROBOT_NAMES = ("quadruped", "humanoid")
CAMERA_HEIGHT = {"quadruped": 0.35, "humanoid": 1.22}      # m, from the MJCFs


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def robot_env(request):
    cfg = EnvConfig(robot=request.param, task="empty", scene=TINY_SCENE,
                    camera=CameraConfig(height=16, width=16, history=2))
    env = SidewalkEnv(cfg)
    return request.param, env, jax.jit(env.reset), jax.jit(env.step)


def _servo(model: mujoco.MjModel, name: str):
    a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
    return float(model.actuator_gainprm[a, 0]), float(model.actuator_forcerange[a, 1])


def _joint_inertia(model: mujoco.MjModel) -> np.ndarray:
    """Diagonal of the joint-space mass matrix at qpos0 (mass, mass, yaw inertia)."""
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, full)
    return np.diag(full)[:3]


def _lag(target: float, kv: float, fmax: float, inertia: float, t: float, dt=1e-4):
    """Integrate dv/dt = clip(kv (target - v), +-fmax) / inertia from rest: (v, distance)."""
    v = x = 0.0
    for _ in range(int(round(t / dt))):
        v += np.clip(kv * (target - v), -fmax, fmax) / inertia * dt
        x += v * dt
    return v, x


def _clear(state):
    lay = state.info["layout"]
    lay = lay.replace(box_on=jp.zeros_like(lay.box_on), round_on=jp.zeros_like(lay.round_on),
                      ped_on=jp.zeros_like(lay.ped_on))
    return state.replace(info=dict(state.info, layout=lay))


def test_registry_and_mjcf():
    assert {"wheeled", "quadruped", "humanoid"} <= set(ROBOTS)
    for name in ROBOT_NAMES:
        r = make_robot(name)
        m = r.spec().compile()
        assert m.nq == 3 and m.nu == 3            # planar base: x, y, yaw; three servos
        assert r.v_max > 0 and r.w_max > 0


def test_camera_height_and_goal_camera(robot_env):
    name, env, reset, _ = robot_env
    s = reset(jax.random.PRNGKey(1))
    z = float(s.data.cam_xpos[env.camera_id][2])
    assert z == pytest.approx(CAMERA_HEIGHT[name], abs=1e-4)
    # the goal image is taken from the same height
    assert float(env._goal_camera(s.info["layout"])[0][2]) == pytest.approx(z, abs=1e-4)


def test_follows_the_command_with_the_servo_lag(robot_env):
    name, env, reset, step = robot_env
    m = env.mj_model
    s = _clear(reset(jax.random.PRNGKey(2)))
    s = s.replace(info=dict(s.info, layout=s.info["layout"].replace(
        goal=s.info["layout"].start + 50.0)))      # far away: no arrival
    xy0, yaw0 = env.robot.pose(s.data.qpos)
    # straight waypoints at 1 m/s: the PD controller commands v = 1, w = 0
    t = (jp.arange(env.cfg.horizon) + 1) * env.cfg.control_dt
    straight = jp.stack([t, jp.zeros_like(t)], -1)
    v_cmd, w_cmd = pd_control(straight, env.cfg.pd_index, env.cfg.control_dt,
                              env.robot.v_max, env.robot.w_max)
    assert float(v_cmd) == pytest.approx(1.0) and float(w_cmd) == 0.0
    steps = 10
    for _ in range(steps):
        s = step(s, straight)
    assert float(s.done) == 0.0
    xy, yaw = env.robot.pose(s.data.qpos)
    d = np.asarray(xy - xy0)
    heading = np.array([np.cos(float(yaw0)), np.sin(float(yaw0))])
    inertia = _joint_inertia(m)              # [mass, mass, I_zz] of the planar joints
    v_ref, x_ref = _lag(1.0, *_servo(m, "forward"), inertia[0], steps * env.cfg.control_dt)
    assert float(d @ heading) == pytest.approx(x_ref, rel=0.03)
    assert abs(float(d @ np.array([-heading[1], heading[0]]))) < 0.02      # no side slip
    assert float(np.linalg.norm(s.data.qvel[:2])) == pytest.approx(v_ref, rel=0.03)
    assert abs(float(yaw - yaw0)) < 1e-3
    # a waypoint behind and to the left: turn in place at w_max
    back = jp.zeros((env.cfg.horizon, 2)).at[:].set(jp.array([-1.0, 0.5]))
    s = s.replace(data=s.data.replace(qvel=jp.zeros_like(s.data.qvel)))
    _, yaw1 = env.robot.pose(s.data.qpos)
    for _ in range(5):
        s = step(s, back)
    _, yaw2 = env.robot.pose(s.data.qpos)
    _, turn_ref = _lag(env.robot.w_max, *_servo(m, "turn"), inertia[2], 5 * env.cfg.control_dt)
    assert float(yaw2 - yaw1) == pytest.approx(turn_ref, rel=0.05)


def test_collision_hull_terminates(robot_env):
    _, env, reset, step = robot_env
    s = _clear(reset(jax.random.PRNGKey(3)))
    lay = s.info["layout"]
    xy, yaw = env.robot.pose(s.data.qpos)
    ahead = lambda d: xy + d * jp.stack([jp.cos(yaw), jp.sin(yaw)])
    lay = lay.replace(box_on=lay.box_on.at[0].set(True),
                      box_pos=lay.box_pos.at[0].set(ahead(1.2)),
                      box_half=lay.box_half.at[0].set(jp.array([0.3, 0.3, 0.4])),
                      box_yaw=lay.box_yaw.at[0].set(0.0), goal=ahead(8.0))
    s = s.replace(info=dict(s.info, layout=lay))
    t = (jp.arange(env.cfg.horizon) + 1) * env.cfg.control_dt
    straight = jp.stack([t, jp.zeros_like(t)], -1)
    for _ in range(12):
        s = step(s, straight)
        if float(s.done):
            break
    assert float(s.done) == 1.0 and int(s.info["terminal_reason"]) == 3
