"""Legged robots that walk: every joint simulated in MJX, driven by a frozen locomotion policy.

The hierarchy of the paper's legged robots (and of navigation stacks over a learned gait):
each 5 Hz navigation step the waypoint tracker's (v, w) becomes a (vx, 0, wz) command,
clipped to the range the locomotion policy was trained on; the policy (``envs.locomotion``,
a file written by ``s2e locomotion train``, shipped in ``assets/locomotion/``) then runs at
50 Hz for ``control_dt / ctrl_dt`` steps, each setting PD joint targets held for
``ctrl_dt / sim_dt`` physics substeps. Feet touch the ground through explicit pairs; the
"chassis" hull hits obstacles and pedestrians; a fall (trunk tilted past 60 degrees or too
low) ends the episode. The camera rides on the trunk, so it sees the gait.
"""

from __future__ import annotations

import jax
import jax.numpy as jp
import mujoco

from envs import locomotion as loco
from envs._mjx import mjx
from envs.robots.base import Robot


class WalkingRobot(Robot):
    """A Go2-class (``quadruped``) or G1-class (``humanoid``) robot on its own legs."""

    chassis_geom = "chassis"
    camera = "front"
    reads_derived = True      # the walking policy reads the gyro and the body's gravity

    def __init__(self, kind: str, policy: str = ""):
        self.kind = kind
        body = loco.BODIES[kind]
        self.xml = body.scene.replace("_scene", "")          # the robot file, no floor
        self.body = body
        self.policy = loco.load_policy(policy or loco.shipped_policy(kind))
        if self.policy.env_cfg.robot != kind:
            raise ValueError(f"locomotion policy {policy}: trained for "
                             f"{self.policy.env_cfg.robot}, not {kind}")
        cfg = self.policy.env_cfg
        self.physics_dt = cfg.sim_dt
        self.hold_substeps = round(cfg.ctrl_dt / cfg.sim_dt)
        c = cfg.command
        self.v_max = float(c.vx[1])
        self.w_max = float(c.wz[1])
        self.footprint_radius = 0.38 if kind == "quadruped" else 0.28
        self._clock = cfg.gait_hz[1] > 0

    def required(self):
        feet = tuple(s.replace("_site", "") for s in self.body.feet)
        return {"geom": (self.chassis_geom, *feet), "camera": (self.camera,),
                "body": (self.body.root,)}

    def finish_spec(self, spec: mujoco.MjSpec) -> None:
        """Foot-floor contact pairs (the scene's floor geom is named ``floor``)."""
        for site in self.body.feet:
            spec.add_pair(geomname1=site.replace("_site", ""), geomname2="floor", condim=3,
                          friction=[0.6, 0.6, 0.005, 0.0001, 0.0001])

    def bind(self, model: mujoco.MjModel) -> None:
        """Read indices from the compiled scene model (sensors, root, home pose)."""
        key = model.key("home").id
        self._qpos0 = jp.asarray(model.key_qpos[key])
        self._home = jp.asarray(model.key_ctrl[key])
        self.spawn_z = float(model.key_qpos[key][2])
        self._root = model.body(self.body.root).id
        self._gyro = int(model.sensor_adr[model.sensor("gyro").id])

    def init_qpos(self, model, xy, yaw):
        quat = jp.stack([jp.cos(yaw / 2), 0.0 * yaw, 0.0 * yaw, jp.sin(yaw / 2)])
        return self._qpos0.at[:2].set(xy).at[3:7].set(quat)

    def command(self, v, w):
        return jp.stack([jp.clip(v, 0.0, self.v_max), jp.zeros_like(v),
                         jp.clip(w, -self.w_max, self.w_max)])

    def control_state(self) -> dict[str, jax.Array]:
        """The locomotion policy's memory: its last action and (humanoid) the gait clock."""
        cfg = self.policy.env_cfg
        hz = 0.5 * (cfg.gait_hz[0] + cfg.gait_hz[1])
        return {"last_act": jp.zeros(12), "phase": jp.array([0.0, jp.pi]),
                "phase_dt": jp.full((2,), 2 * jp.pi * hz * cfg.ctrl_dt)}

    def control(self, data: mjx.Data, v, w, state: dict):
        """One 50 Hz locomotion step -> (PD targets ``[12]``, new state)."""
        cmd = self.command(v, w)
        gyro = data.sensordata[self._gyro:self._gyro + 3]
        grav = loco.gravity_in_body(data, self._root)
        obs = loco.proprio(gyro, grav, data.qpos[7:] - self._home, data.qvel[6:],
                           state["last_act"], cmd, state["phase"] if self._clock else None)
        act = self.policy.act({"state": obs})
        target = self._home + self.policy.env_cfg.action_scale * act
        return target, dict(state, last_act=act, phase=state["phase"] + state["phase_dt"])

    def fell(self, data: mjx.Data) -> jax.Array:
        return loco.fallen(data, self._root, self.policy.env_cfg.fall_height)

