"""Joystick locomotion in MJX: a Go2-class quadruped and a G1-class humanoid walk to a command.

    import envs
    env = envs.make("go2-joystick")              # or "g1-joystick"
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    state = jax.jit(env.step)(state, jp.zeros(env.action_size))

A pure, unbatched brax ``Env`` (``brax.envs.base.State``), so ``brax.training.agents.ppo``
trains it as is (``s2e locomotion train``). 50 Hz control: the action (12 joint offsets in
[-1, 1]) sets position targets ``home + action_scale * action`` of PD servos; the physics runs
``ctrl_dt / sim_dt`` MJX substeps. Observations (a dict): ``state`` for the actor
(proprioception: gyro, gravity in the body frame, joint angles minus home, joint velocities,
last action, command; a gait clock for the humanoid) and ``privileged_state`` for the critic
(plus true body velocity, height, feet contacts / air time, actuator torques, the episode's
friction and mass scale, the push). Rewards are named terms (``REWARDS``) whose scales live in
``LocomotionConfig.reward``; the weighted sum times ``ctrl_dt`` is clipped at 0 (as the MJX
locomotion suites do). Per-world domain randomisation (floor friction, link masses) is drawn
at reset and kept by the world; pushes kick the base velocity on a random clock.
Episode time-out and auto-reset come from brax's training wrappers; on a termination the env
resets its own per-episode info (command, clocks, last action) in the same step.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import pathlib
from typing import Any, Literal

import jax
import jax.numpy as jp
import mujoco
import numpy as np

from envs._mjx import mjx  # before brax, which imports mujoco.mjx (envs/_mjx.py)

# isort: split
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers import training as brax_training
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import networks as ppo_networks
from flax import serialization

from envs.robots.base import RobotModelError, assets_dir
from envs.typed_config import from_dict

SHIPPED = {"quadruped": "go2", "humanoid": "g1"}


@dataclasses.dataclass(frozen=True)
class LocoRewardConfig:
    """Scales of the named reward terms (0 turns a term off); see ``REWARDS``."""

    tracking_lin_vel: float = 1.0     # exp(-|cmd_xy - v_xy|^2 / sigma)
    tracking_ang_vel: float = 0.5     # exp(-(cmd_wz - w_z)^2 / sigma)
    # exp(-|cmd_xy - v_xy|^2 / tracking_sigma_fine): the slow end's gradient. With sigma 0.25
    # standing still at a 0.1 m/s command keeps 96% of tracking_lin_vel (exp(-0.04)), with
    # sigma_fine 0.02 61% (exp(-0.5)). On for the quadruped since 2026-12-21 (its 0.1 m/s
    # commands went from standing still to 72%); off for the humanoid, whose gait clock
    # already steps at the slow end (BENCHMARKS.md, issue 18)
    tracking_lin_vel_fine: float = 1.0
    lin_vel_z: float = -0.5           # v_z^2
    ang_vel_xy: float = -0.05         # |w_xy|^2
    orientation: float = -5.0         # |gravity_xy in the body frame|^2
    base_height: float = 0.0          # (z - height_target)^2
    pose: float = 0.5                 # exp(-sum w_j (q_j - home_j)^2)
    feet_air_time: float = 0.1        # sum over touch-downs of (air time - air_time_target)
    feet_clearance: float = -2.0      # sum (foot z - swing_height)^2 |foot v_xy| over feet
    feet_slip: float = -0.1           # sum over feet in contact of |foot v_xy|^2
    feet_phase: float = 0.0           # exp(-sum (foot z - clock target)^2 / 0.01), humanoid
    torques: float = -2e-4            # |tau|^2
    action_rate: float = -0.01        # |a - a_prev|^2
    energy: float = -1e-3             # |tau . qdot|
    dof_pos_limits: float = -1.0      # joint angle beyond 95% of its range
    stand_still: float = -1.0         # |q - home|_1 when the command is zero
    termination: float = -1.0         # a fall
    alive: float = 0.0                # 1 per step


@dataclasses.dataclass(frozen=True)
class CommandConfig:
    """The (vx, vy, wz) command: ranges, zeroed components, navigation-like switching."""

    vx: tuple[float, float] = (-0.6, 1.5)
    vy: tuple[float, float] = (-0.6, 0.6)
    wz: tuple[float, float] = (-1.5, 1.5)
    keep_prob: tuple[float, float, float] = (0.9, 0.4, 0.6)   # else that component is 0
    zero_prob: float = 0.1           # the whole command 0 (stand still)
    slow_prob: float = 0.15          # vx in 0.1-0.3 m/s, no vy: the slow end a planner uses
    resample_s: float = 5.0          # mean seconds between commands (exponential)
    nav_prob: float = 0.5            # worlds whose command changes every nav_change_s
    nav_change_s: tuple[float, float] = (0.2, 1.0)


@dataclasses.dataclass(frozen=True)
class RandomizeConfig:
    """Domain randomisation per world (drawn at reset) and pushes during episodes."""

    friction: tuple[float, float] = (0.4, 1.0)     # foot-floor friction
    mass_scale: tuple[float, float] = (0.9, 1.1)   # every link's mass
    payload: tuple[float, float] = (-1.0, 1.0)     # kg added to the root body
    push_every_s: tuple[float, float] = (2.0, 5.0)
    push_speed: tuple[float, float] = (0.0, 0.5)   # m/s added to the base xy velocity
    joint_noise: float = 0.03       # observation noise (uniform +-), rad
    vel_noise: float = 1.5          # rad/s on joint velocities
    gyro_noise: float = 0.2
    gravity_noise: float = 0.05


@dataclasses.dataclass(frozen=True)
class LocomotionConfig:
    """One joystick locomotion env: robot, timing, servos, commands, rewards, randomisation."""

    robot: Literal["quadruped", "humanoid"] = "quadruped"
    ctrl_dt: float = 0.02            # 50 Hz policy
    sim_dt: float = 0.004            # MJX substep
    episode_steps: int = 1000        # 20 s
    action_scale: float = 0.5
    tracking_sigma: float = 0.25
    tracking_sigma_fine: float = 0.02   # of reward.tracking_lin_vel_fine
    height_target: float = 0.27      # m, the root body's standing height
    fall_height: float = 0.15        # root below this, or tilted past 60 degrees: a fall
    swing_height: float = 0.08       # m, foot clearance target / clock swing apex
    air_time_target: float = 0.1     # s
    gait_hz: tuple[float, float] = (0.0, 0.0)   # gait clock frequency range; 0: no clock
    command: CommandConfig = CommandConfig()
    reward: LocoRewardConfig = LocoRewardConfig()
    randomize: RandomizeConfig = RandomizeConfig()


@dataclasses.dataclass(frozen=True)
class _Body:
    """What the env needs to know about a robot's MJCF."""

    scene: str                 # file in assets/
    root: str                  # the free-floating body
    feet: tuple[str, ...]      # foot sites (sole centres)
    foot_radius: float         # sole height above the site when touching (0 for boxes)
    pose_weights: tuple[float, ...]   # per joint, for the pose term


BODIES: dict[str, _Body] = {
    "quadruped": _Body("go2_scene.xml", "trunk",
                       ("FL_foot_site", "FR_foot_site", "RL_foot_site", "RR_foot_site"),
                       0.022, (1.0, 1.0, 0.1) * 4),
    "humanoid": _Body("g1_scene.xml", "pelvis", ("left_foot_site", "right_foot_site"),
                      0.0, (1.0, 1.0, 1.0, 0.1, 0.5, 0.5) * 2),
}

# per-robot defaults (registered as "go2-joystick" / "g1-joystick" in envs/__init__.py)
HUMANOID_DEFAULTS: dict[str, Any] = {
    "robot": "humanoid", "sim_dt": 0.004, "height_target": 0.75, "fall_height": 0.45,
    "swing_height": 0.12, "air_time_target": 0.3, "gait_hz": (1.25, 1.5),
    "tracking_sigma": 0.25,
    "command": {"vx": (-0.5, 1.0), "vy": (-0.4, 0.4), "wz": (-1.0, 1.0)},
    "reward": {"tracking_ang_vel": 0.75, "tracking_lin_vel_fine": 0.0, "ang_vel_xy": -0.15,
               "orientation": -2.0, "pose": 0.25, "feet_air_time": 2.0, "feet_clearance": 0.0,
               "feet_slip": -0.25, "feet_phase": 1.0, "termination": -100.0, "torques": -2.5e-5,
               "energy": 0.0, "alive": 0.0, "base_height": -10.0},
    "randomize": {"push_every_s": (5.0, 10.0)},
}


def _in_range(key, lo_hi, shape=()):
    return jax.random.uniform(key, shape, minval=lo_hi[0], maxval=lo_hi[1])


class JoystickEnv(Env):
    """A legged robot tracking a velocity command on flat ground (pure, unbatched)."""

    def __init__(self, cfg: LocomotionConfig):
        self.cfg = cfg
        self.body = BODIES[cfg.robot]
        path = assets_dir() / self.body.scene
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except Exception as e:
            raise RobotModelError(f"{path}: malformed MJCF: {e}") from None
        n_sub = round(cfg.ctrl_dt / cfg.sim_dt)
        if n_sub < 1 or abs(n_sub * cfg.sim_dt - cfg.ctrl_dt) > 1e-9:
            raise ValueError(f"ctrl_dt {cfg.ctrl_dt} is not a multiple of sim_dt {cfg.sim_dt}")
        model.opt.timestep = cfg.sim_dt
        self.n_substeps = n_sub
        self.mj_model = model
        self.mjx_model = mjx.put_model(model)
        key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
        if key < 0 or model.nu != 12 or model.nq != 19:
            raise RobotModelError(f"{path}: need a free root, 12 actuated joints and a 'home' "
                                  f"keyframe (nq {model.nq}, nu {model.nu}, home {key >= 0})")
        self._qpos0 = jp.asarray(model.key_qpos[key])
        self._home = jp.asarray(model.key_ctrl[key])
        self._root = model.body(self.body.root).id
        self._feet = jp.asarray([model.site(s).id for s in self.body.feet])
        lo, hi = model.jnt_range[1:].T
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        self._soft_lo, self._soft_hi = jp.asarray(mid - 0.95 * half), jp.asarray(mid + 0.95 * half)
        self._ctrl_lo, self._ctrl_hi = jp.asarray(model.actuator_ctrlrange.T)
        self._gyro = model.sensor_adr[model.sensor("gyro").id]
        self._linvel = model.sensor_adr[model.sensor("local_linvel").id]
        self._pose_w = jp.asarray(self.body.pose_weights)
        self._mass0 = jp.asarray(model.body_mass)
        self._clock = cfg.gait_hz[1] > 0

    # -- brax Env interface ------------------------------------------------------------
    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        n_state = 3 + 3 + 12 + 12 + 12 + 3 + (4 if self._clock else 0)
        n_feet = len(self.body.feet)
        return {"state": (n_state,),
                "privileged_state": (n_state + 3 + 3 + 3 + 1 + 2 * n_feet + 12 + 2 + 2 + 2,)}

    @property
    def action_size(self) -> int:
        return 12

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array) -> State:
        """A standing robot at a random xy / yaw, with this world's friction and masses."""
        k_pos, k_yaw, k_vel, k_dr, k_info = jax.random.split(rng, 5)
        qpos = self._qpos0.at[:2].add(_in_range(k_pos, (-0.5, 0.5), (2,)))
        yaw = _in_range(k_yaw, (-jp.pi, jp.pi))
        qpos = qpos.at[3:7].set(jp.array([jp.cos(yaw / 2), 0.0, 0.0, jp.sin(yaw / 2)]))
        qvel = jp.zeros(self.mjx_model.nv).at[:3].set(_in_range(k_vel, (-0.2, 0.2), (3,)))
        dr = self._draw_randomization(k_dr)
        data = mjx.make_data(self.mjx_model).replace(qpos=qpos, qvel=qvel, ctrl=self._home)
        data = mjx.forward(self._model(dr), data)
        info = dict(self._episode_info(k_info, data), rng=k_info, **dr)
        obs = self._obs(data, info, jax.random.PRNGKey(0))
        metrics = {f"reward/{k}": jp.zeros(()) for k in active_terms(self.cfg.reward)}
        metrics.update(tracking_error_v=jp.zeros(()), tracking_error_w=jp.zeros(()),
                       fall=jp.zeros(()))
        return State(data, obs, jp.zeros(()), jp.zeros(()), metrics, info)

    def step(self, state: State, action: jax.Array) -> State:
        """One 50 Hz control step: PD targets, substeps, push, rewards, observation."""
        cfg, info = self.cfg, dict(state.info)
        rng, k_push, k_noise, k_cmd, k_reset = jax.random.split(info["rng"], 5)
        info["rng"] = rng
        model = self._model(info)
        target = jp.clip(self._home + cfg.action_scale * action, self._ctrl_lo, self._ctrl_hi)
        data, info = _push(state.pipeline_state, info, k_push, cfg)
        data = data.replace(ctrl=target)
        data = jax.lax.fori_loop(0, self.n_substeps, lambda _, d: mjx.step(model, d), data)

        feet = self._feet_state(data, info)
        done = self._fell(data)
        terms = _reward_terms(self, data, action, info, feet, done)
        reward = sum(getattr(cfg.reward, k) * v for k, v in terms.items())
        reward = jp.clip(reward * cfg.ctrl_dt, 0.0, 1e4)

        info.update(last_act=action, feet_air_time=feet["air_time"],
                    last_contact=feet["contact"], feet_pos=feet["pos"],
                    step=info["step"] + 1, phase=info["phase"] + info["phase_dt"])
        info = _advance_command(info, k_cmd, cfg)
        # the brax auto-reset restores the physics state; start the episode's clocks here
        fresh = self._episode_info(k_reset, data)
        info = {k: (jp.where(_bcast(done, v), fresh[k], v) if k in fresh else v)
                for k, v in info.items()}
        obs = self._obs(data, info, k_noise)
        v_err, w_err = _tracking_errors(self, data, state.info["command"])
        metrics = dict(state.metrics, **{f"reward/{k}": v for k, v in terms.items()})
        metrics.update(tracking_error_v=v_err, tracking_error_w=w_err, fall=done)
        return State(data, obs, reward, done, metrics, info)

    # -- pieces ------------------------------------------------------------------------
    def _draw_randomization(self, key: jax.Array) -> dict[str, jax.Array]:
        r = self.cfg.randomize
        k_f, k_m, k_p = jax.random.split(key, 3)
        scale = _in_range(k_m, r.mass_scale, self._mass0.shape)
        mass = (self._mass0 * scale).at[self._root].add(_in_range(k_p, r.payload))
        return {"friction": _in_range(k_f, r.friction), "body_mass": mass}

    def _model(self, info) -> mjx.Model:
        """This world's model: its foot-floor friction and link masses."""
        pf = self.mjx_model.pair_friction
        pf = pf.at[:, :2].set(jp.broadcast_to(info["friction"], pf[:, :2].shape))
        return self.mjx_model.replace(pair_friction=pf, body_mass=info["body_mass"])

    def _episode_info(self, key: jax.Array, data: mjx.Data) -> dict[str, jax.Array]:
        cfg = self.cfg
        k_cmd, k_nav, k_hz, k_ph, k_t = jax.random.split(key, 5)
        hz = _in_range(k_hz, cfg.gait_hz) if self._clock else jp.zeros(())
        phase0 = jp.array([0.0, jp.pi]) if self.cfg.robot == "humanoid" else jp.zeros(2)
        n_feet = len(self.body.feet)
        return {
            "command": sample_command(k_cmd, cfg.command),
            "nav": jax.random.bernoulli(k_nav, cfg.command.nav_prob),
            "cmd_left": jp.maximum(jax.random.exponential(k_t) * cfg.command.resample_s, 0.2),
            "push_left": _in_range(k_ph, cfg.randomize.push_every_s),
            "last_act": jp.zeros(12),
            "feet_air_time": jp.zeros(n_feet),
            "last_contact": jp.ones(n_feet, bool),
            "feet_pos": data.site_xpos[self._feet],
            "phase": phase0, "phase_dt": jp.broadcast_to(2 * jp.pi * hz * cfg.ctrl_dt, (2,)),
            "step": jp.zeros((), jp.int32),
            "push": jp.zeros(2),
        }

    def _feet_state(self, data: mjx.Data, info) -> dict[str, jax.Array]:
        pos = data.site_xpos[self._feet]                          # [F, 3]
        vel = (pos - info["feet_pos"]) / self.cfg.ctrl_dt
        contact = pos[:, 2] < self.body.foot_radius + 0.005
        air = info["feet_air_time"] + self.cfg.ctrl_dt
        first = contact & ~info["last_contact"]
        return {"pos": pos, "vel": vel, "contact": contact, "first_contact": first,
                "air_time_at_touch": air, "air_time": jp.where(contact, 0.0, air)}

    def _gravity(self, data: mjx.Data) -> jax.Array:
        return gravity_in_body(data, self._root)

    def _fell(self, data: mjx.Data) -> jax.Array:
        return fallen(data, self._root, self.cfg.fall_height).astype(jp.float32)

    def _obs(self, data: mjx.Data, info, key: jax.Array) -> dict[str, jax.Array]:
        r = self.cfg.randomize
        ks = jax.random.split(key, 4)

        def noisy(k, x, s):
            return x + s * jax.random.uniform(k, x.shape, minval=-1.0, maxval=1.0)

        gyro = data.sensordata[self._gyro:self._gyro + 3]
        linvel = data.sensordata[self._linvel:self._linvel + 3]
        grav = self._gravity(data)
        q, qd = data.qpos[7:] - self._home, data.qvel[6:]
        state = proprio(noisy(ks[0], gyro, r.gyro_noise), noisy(ks[1], grav, r.gravity_noise),
                        noisy(ks[2], q, r.joint_noise), noisy(ks[3], qd, r.vel_noise),
                        info["last_act"], info["command"],
                        info["phase"] if self._clock else None)
        feet_z = data.site_xpos[self._feet, 2]
        priv = jp.concatenate([
            state, linvel, gyro, grav, data.qpos[2:3], feet_z, info["feet_air_time"],
            data.actuator_force, info["friction"][None], info["body_mass"][self._root][None],
            info["push"], jp.stack([info["cmd_left"], info["push_left"]])])
        return {"state": state, "privileged_state": priv}


class StaggeredStart(Wrapper):
    """Around brax's training wrappers: ``reset`` sets each world's episode clock
    (``info["steps"]``, brax's ``EpisodeWrapper``) to a random step in [0, episode_length),
    so the first episodes are truncated at staggered times; auto-resets then start at 0."""

    def __init__(self, env, episode_length: int):
        super().__init__(env)
        self.episode_length = int(episode_length)

    def reset(self, rng: jax.Array):
        state = self.env.reset(rng)
        flat = rng.reshape(-1, rng.shape[-1])
        start = jax.vmap(lambda k: jax.random.randint(jax.random.fold_in(k, 0x5747), (), 0,
                                                      self.episode_length))(flat)
        steps = state.info["steps"]
        state.info["steps"] = start.reshape(steps.shape).astype(steps.dtype)
        return state


def wrap_for_training(staggered: bool):
    """brax's ``wrap_env_fn``: its usual training wrappers, then ``StaggeredStart``."""
    def wrap(env, episode_length=1000, action_repeat=1, randomization_fn=None):
        env = brax_training.wrap(env, episode_length, action_repeat, randomization_fn)
        return StaggeredStart(env, episode_length) if staggered else env
    return wrap


def gravity_in_body(data: mjx.Data, root: int) -> jax.Array:
    """Gravity direction in the root body's frame ``[3]`` ((0, 0, -1) when upright)."""
    return data.xmat[root].T @ jp.array([0.0, 0.0, -1.0])


def fallen(data: mjx.Data, root: int, fall_height: float) -> jax.Array:
    """A fall ``[]`` bool: the root tilted past 60 degrees, below ``fall_height``, or a
    non-finite state."""
    up_z = -gravity_in_body(data, root)[2]
    bad = ~jp.isfinite(data.qpos).all() | ~jp.isfinite(data.qvel).all()
    return (up_z < 0.5) | (data.qpos[2] < fall_height) | bad


def proprio(gyro, gravity, q, qd, last_act, command, phase=None) -> jax.Array:
    """The actor's observation ``[45]`` (``[49]`` with a gait clock): body angular velocity,
    gravity in the body frame, joint angles minus home, joint velocities, last action,
    command (vx, vy, wz), and cos / sin of the two feet's clock phases."""
    clock = [] if phase is None else [jp.cos(phase), jp.sin(phase)]
    return jp.concatenate([gyro, gravity, q, qd, last_act, command, *clock])


def _bcast(done: jax.Array, like: jax.Array) -> jax.Array:
    return jp.reshape(done > 0, (1,) * jp.ndim(like)) if jp.ndim(like) else done > 0


def sample_command(key: jax.Array, c: CommandConfig) -> jax.Array:
    """One (vx, vy, wz) command ``[3]``: uniform per component, some zeroed, some slow."""
    k_v, k_keep, k_zero, k_slow, k_sv = jax.random.split(key, 5)
    lo = jp.array([c.vx[0], c.vy[0], c.wz[0]])
    hi = jp.array([c.vx[1], c.vy[1], c.wz[1]])
    cmd = jax.random.uniform(k_v, (3,), minval=lo, maxval=hi)
    cmd = cmd * jax.random.bernoulli(k_keep, jp.asarray(c.keep_prob))
    slow = jp.array([jax.random.uniform(k_sv, minval=0.1, maxval=0.3), 0.0, cmd[2]])
    cmd = jp.where(jax.random.bernoulli(k_slow, c.slow_prob), slow, cmd)
    return jp.where(jax.random.bernoulli(k_zero, c.zero_prob), jp.zeros(3), cmd)


def _advance_command(info, key: jax.Array, cfg: LocomotionConfig):
    """Count down to the next command; navigation-like worlds switch every 0.2-1 s."""
    c = cfg.command
    k_new, k_t, k_nav = jax.random.split(key, 3)
    left = info["cmd_left"] - cfg.ctrl_dt
    change = left <= 0
    wait = jp.where(info["nav"], _in_range(k_nav, c.nav_change_s),
                    jp.maximum(jax.random.exponential(k_t) * c.resample_s, 0.2))
    return dict(info, command=jp.where(change, sample_command(k_new, c), info["command"]),
                cmd_left=jp.where(change, wait, left))


def _push(data: mjx.Data, info, key: jax.Array, cfg: LocomotionConfig) -> mjx.Data:
    """On the push clock, add a random horizontal velocity to the base (recorded in info)."""
    r = cfg.randomize
    k_dir, k_mag, k_t = jax.random.split(key, 3)
    left = info["push_left"] - cfg.ctrl_dt
    now = left <= 0
    ang = jax.random.uniform(k_dir, maxval=2 * jp.pi)
    kick = _in_range(k_mag, r.push_speed) * jp.array([jp.cos(ang), jp.sin(ang)]) * now
    info = dict(info, push_left=jp.where(now, _in_range(k_t, r.push_every_s), left), push=kick)
    return data.replace(qvel=data.qvel.at[:2].add(kick)), info


def body_velocity(env: JoystickEnv, data: mjx.Data) -> tuple[jax.Array, jax.Array]:
    """Root linear velocity in the root frame ``[3]`` and its angular velocity ``[3]``."""
    lin = data.sensordata[env._linvel:env._linvel + 3]
    ang = data.sensordata[env._gyro:env._gyro + 3]
    return lin, ang


def _tracking_errors(env: JoystickEnv, data: mjx.Data, cmd: jax.Array):
    lin, ang = body_velocity(env, data)
    return jp.linalg.norm(cmd[:2] - lin[:2]), jp.abs(cmd[2] - ang[2])


# -- reward terms: each (env, data, action, info, feet, done) -> [] --------------------------
def _lin_tracking(env, d, info, sigma: float):
    lin, _ = body_velocity(env, d)
    return jp.exp(-jp.sum((info["command"][:2] - lin[:2]) ** 2) / sigma)


def r_tracking_lin_vel(env, d, a, info, feet, done):
    return _lin_tracking(env, d, info, env.cfg.tracking_sigma)


def r_tracking_lin_vel_fine(env, d, a, info, feet, done):
    return _lin_tracking(env, d, info, env.cfg.tracking_sigma_fine)


def r_tracking_ang_vel(env, d, a, info, feet, done):
    _, ang = body_velocity(env, d)
    return jp.exp(-((info["command"][2] - ang[2]) ** 2) / env.cfg.tracking_sigma)


def r_lin_vel_z(env, d, a, info, feet, done):
    return d.qvel[2] ** 2


def r_ang_vel_xy(env, d, a, info, feet, done):
    return jp.sum(body_velocity(env, d)[1][:2] ** 2)


def r_orientation(env, d, a, info, feet, done):
    return jp.sum(env._gravity(d)[:2] ** 2)


def r_base_height(env, d, a, info, feet, done):
    return (d.qpos[2] - env.cfg.height_target) ** 2


def r_pose(env, d, a, info, feet, done):
    return jp.exp(-jp.sum(env._pose_w * (d.qpos[7:] - env._home) ** 2))


def r_feet_air_time(env, d, a, info, feet, done):
    moving = jp.linalg.norm(info["command"]) > 0.05
    t = feet["air_time_at_touch"] - env.cfg.air_time_target
    return jp.sum(t * feet["first_contact"]) * moving


def r_feet_clearance(env, d, a, info, feet, done):
    speed = jp.linalg.norm(feet["vel"][:, :2], axis=-1)
    height = feet["pos"][:, 2] - env.body.foot_radius
    return jp.sum((height - env.cfg.swing_height) ** 2 * jp.sqrt(speed + 1e-6))


def r_feet_slip(env, d, a, info, feet, done):
    return jp.sum(feet["contact"] * jp.sum(feet["vel"][:, :2] ** 2, axis=-1))


def r_feet_phase(env, d, a, info, feet, done):
    """Feet follow the gait clock: lifted to ``swing_height`` in the swing half, down after."""
    swing = jp.clip(jp.sin(info["phase"]), 0.0, None)      # [2]
    target = env.cfg.swing_height * swing
    height = feet["pos"][:, 2] - env.body.foot_radius
    moving = jp.linalg.norm(info["command"]) > 0.05
    return jp.exp(-jp.sum((height - target) ** 2) / 0.01) * moving


def r_torques(env, d, a, info, feet, done):
    return jp.sum(d.actuator_force ** 2)


def r_action_rate(env, d, a, info, feet, done):
    return jp.sum((a - info["last_act"]) ** 2)


def r_energy(env, d, a, info, feet, done):
    return jp.sum(jp.abs(d.actuator_force * d.qvel[6:]))


def r_dof_pos_limits(env, d, a, info, feet, done):
    q = d.qpos[7:]
    return jp.sum(jp.clip(env._soft_lo - q, 0.0) + jp.clip(q - env._soft_hi, 0.0))


def r_stand_still(env, d, a, info, feet, done):
    still = jp.linalg.norm(info["command"]) <= 0.05
    return jp.sum(jp.abs(d.qpos[7:] - env._home)) * still


def r_termination(env, d, a, info, feet, done):
    return done


def r_alive(env, d, a, info, feet, done):
    return jp.ones(())


REWARDS = {f.name: globals()[f"r_{f.name}"] for f in dataclasses.fields(LocoRewardConfig)}


def active_terms(scales: LocoRewardConfig) -> tuple[str, ...]:
    """The reward terms whose scale is not 0 (the ones computed and logged)."""
    return tuple(k for k in REWARDS if getattr(scales, k) != 0.0)


def _reward_terms(env, data, action, info, feet, done) -> dict[str, jax.Array]:
    """Every active term, unscaled."""
    return {k: jp.asarray(REWARDS[k](env, data, action, info, feet, done), jp.float32)
            for k in active_terms(env.cfg.reward)}


# -- the walking policy file (written by `s2e locomotion train`) -----------------------
def make_networks(policy_hidden, value_hidden, obs_size: dict, action_size: int):
    """brax PPO networks: the actor on ``state``, the critic on ``privileged_state``, both
    behind the running-statistics observation normaliser."""
    return ppo_networks.make_ppo_networks(
        obs_size, action_size, preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=tuple(policy_hidden),
        value_hidden_layer_sizes=tuple(value_hidden),
        policy_obs_key="state", value_obs_key="privileged_state")


def inference_fn(policy_hidden, value_hidden, obs_size: dict, action_size: int, params):
    """The deterministic actor of ``params`` ((normaliser, policy) or with the value too):
    ``fn(obs, key) -> (action, extras)``."""
    nets = make_networks(policy_hidden, value_hidden, obs_size, action_size)
    return ppo_networks.make_inference_fn(nets)(params, deterministic=True)


def init_params(policy_hidden, value_hidden, obs_size: dict, action_size: int,
                key: jax.Array):
    """(normaliser, policy, value) parameters of fresh networks (the checkpoint template)."""
    nets = make_networks(policy_hidden, value_hidden, obs_size, action_size)
    k_p, k_v = jax.random.split(key)
    spec = {k: specs.Array(v, jp.dtype("float32")) for k, v in obs_size.items()}
    return (running_statistics.init_state(spec), nets.policy_network.init(k_p),
            nets.value_network.init(k_v))


def save_params(path: pathlib.Path, params) -> None:
    """Write (normaliser, policy, value) as flax msgpack, atomically."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(serialization.to_bytes(jax.device_get(params)))
    tmp.replace(path)


def load_params(path: pathlib.Path, template):
    """Parameters of ``template``'s structure and shapes from ``path`` (else ValueError naming
    the file and the first leaf that differs)."""
    try:
        params = serialization.from_bytes(template, path.read_bytes())
    except Exception as e:  # noqa: BLE001 - msgpack / structure errors: name the file
        raise ValueError(f"{path}: not a locomotion checkpoint of this config's networks "
                         f"({type(e).__name__}: {e})") from None
    got = jax.tree_util.tree_flatten_with_path(params)[0]
    want = jax.tree_util.tree_flatten_with_path(template)[0]
    for (key, a), (_, b) in zip(got, want, strict=True):
        if np.shape(a) != np.shape(b):
            raise ValueError(f"{path}: not a locomotion checkpoint of this config's networks "
                             f"({jax.tree_util.keystr(key)} has shape {np.shape(a)}, the "
                             f"config's networks {np.shape(b)})")
    return params


@dataclasses.dataclass
class LocoPolicy:
    """A trained walking policy: ``act(state_obs [..., n]) -> action [..., 12]`` (deterministic,
    jittable), with the env config it was trained in and its training card."""

    env_cfg: LocomotionConfig
    hidden: tuple[tuple[int, ...], tuple[int, ...]]     # policy, value layer sizes
    params: Any
    card: dict

    @functools.cached_property
    def _policy(self):
        env = JoystickEnv(self.env_cfg)
        return inference_fn(*self.hidden, env.observation_size, env.action_size, self.params)

    def act(self, obs: dict[str, jax.Array]) -> jax.Array:
        return self._policy(obs, jax.random.PRNGKey(0))[0]


def load_policy(path: str | pathlib.Path) -> LocoPolicy:
    """A policy written by :func:`write_policy` (e.g. ``assets/locomotion/go2.msgpack``)."""
    path = pathlib.Path(path)
    meta_path = path.with_suffix(".json")
    if not path.is_file() or not meta_path.is_file():
        raise FileNotFoundError(f"locomotion policy {path} (and {meta_path.name} beside it) "
                                f"not found")
    meta = json.loads(meta_path.read_text())
    if meta.get("format") != "s2e-locomotion-policy":
        raise ValueError(f"{meta_path}: not a locomotion policy card (format "
                         f"{meta.get('format')!r})")
    env_cfg = from_dict(LocomotionConfig, meta["env"])
    hidden = (tuple(meta["ppo"]["policy_hidden"]), tuple(meta["ppo"]["value_hidden"]))
    env = JoystickEnv(env_cfg)
    template = init_params(*hidden, env.observation_size, env.action_size,
                           jax.random.PRNGKey(0))[:2]
    return LocoPolicy(env_cfg, hidden, load_params(path, template), meta["card"])


def shipped_policy(robot: str) -> pathlib.Path:
    """The walking policy shipped for ``robot`` in ``assets/locomotion/``."""
    return assets_dir() / "locomotion" / f"{SHIPPED[robot]}.msgpack"
