"""Quadruped and humanoid robots with their locomotion abstracted.

The paper drives legged robots through a locomotion module (an RL walking policy tracking
the velocity command of the waypoint controller, appendix "Robots in Simulator"). No such
policy ships here, so the closest honest model is what that module delivers: the trunk
moves on a planar base (slide x, slide y, yaw hinge) pushed by body-frame velocity servos on
a site (forward speed and yaw rate tracked with the robot's lag and force limits, side slip
resisted), with the robot's mass, size, collision hull, camera height and speed limits.
Legs and arms are rigid visual geoms; gait dynamics (bobbing, foot contacts) are not
simulated. qpos = ``[x, y, yaw]``.
"""

from __future__ import annotations

import jax
import jax.numpy as jp
import mujoco

from envs.robots.base import Robot


class PlanarBaseRobot(Robot):
    """A robot whose trunk body sits at height ``spawn_z`` on three planar joints."""

    chassis_geom = "chassis"
    camera = "front"

    def required(self):
        return {"geom": (self.chassis_geom,), "camera": (self.camera,),
                "actuator": ("forward", "lateral", "turn"), "body": ("trunk",)}

    def init_qpos(self, model: mujoco.MjModel, xy: jax.Array, yaw: jax.Array) -> jax.Array:
        return jp.asarray(model.qpos0).at[:2].set(xy).at[2].set(yaw)

    def command(self, v: jax.Array, w: jax.Array) -> jax.Array:
        return jp.stack([v, jp.zeros_like(v), w])

    def pose(self, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
        return qpos[:2], qpos[2]


class QuadrupedRobot(PlanarBaseRobot):
    xml = "quadruped_robot.xml"
    v_max = 1.2
    w_max = 1.5
    footprint_radius = 0.38
    spawn_z = 0.3          # the trunk body's height in the MJCF


class HumanoidRobot(PlanarBaseRobot):
    xml = "humanoid_robot.xml"
    v_max = 1.0
    w_max = 1.0
    footprint_radius = 0.28
    spawn_z = 0.0
