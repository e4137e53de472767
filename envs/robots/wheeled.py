"""Differential-drive delivery robot: (v, w) -> wheel speeds through velocity actuators."""

from __future__ import annotations

import jax
import jax.numpy as jp
import mujoco

from envs.robots.base import Robot


class WheeledRobot(Robot):
    xml = "wheeled_robot.xml"
    chassis_geom = "chassis"
    camera = "front"
    v_max = 1.5
    w_max = 1.5
    footprint_radius = 0.43
    wheel_radius = 0.1
    track = 0.4          # distance between the drive wheels
    spawn_z = 0.1

    def required(self):
        return {"geom": (self.chassis_geom,), "camera": (self.camera,),
                "actuator": ("left_wheel", "right_wheel"), "body": ("chassis",)}

    def init_qpos(self, model: mujoco.MjModel, xy: jax.Array, yaw: jax.Array) -> jax.Array:
        q = jp.asarray(model.qpos0)
        quat = jp.stack([jp.cos(yaw / 2), 0.0, 0.0, jp.sin(yaw / 2)])
        return q.at[:2].set(xy).at[2].set(self.spawn_z).at[3:7].set(quat)

    def command(self, v: jax.Array, w: jax.Array) -> jax.Array:
        left = (v - w * self.track / 2) / self.wheel_radius
        right = (v + w * self.track / 2) / self.wheel_radius
        return jp.stack([left, right])
