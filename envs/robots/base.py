"""The robot interface the sidewalk env talks to (wheeled, quadruped, humanoid)."""

from __future__ import annotations

import abc
import pathlib

import jax
import jax.numpy as jp
import mujoco


class RobotModelError(ValueError):
    """A robot MJCF that cannot be loaded or lacks a required element."""


def assets_dir() -> pathlib.Path:
    """The MJCF assets folder, installed (``envs.assets``) or in the repository (``assets/``)."""
    try:
        from importlib.resources import files

        p = pathlib.Path(str(files("envs.assets")))
        if p.is_dir():
            return p
    except (ModuleNotFoundError, TypeError):
        pass
    return pathlib.Path(__file__).resolve().parents[2] / "assets"


def load_spec(path: str | pathlib.Path, required: dict[str, tuple[str, ...]]) -> mujoco.MjSpec:
    """Parse an MJCF file and check it has the named bodies/geoms/cameras/actuators."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise RobotModelError(f"robot MJCF not found: {path}")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        model = spec.compile()
    except Exception as e:  # mujoco raises ValueError with the parser's message
        raise RobotModelError(f"{path}: malformed MJCF: {e}") from None
    kinds = {"body": mujoco.mjtObj.mjOBJ_BODY, "geom": mujoco.mjtObj.mjOBJ_GEOM,
             "camera": mujoco.mjtObj.mjOBJ_CAMERA, "actuator": mujoco.mjtObj.mjOBJ_ACTUATOR}
    for kind, names in required.items():
        for n in names:
            if mujoco.mj_name2id(model, kinds[kind], n) < 0:
                raise RobotModelError(f"{path}: missing {kind} {n!r}")
    return spec


class Robot(abc.ABC):
    """Embodiment: MJCF, (v, w) -> actuator commands, root pose, limits."""

    xml: str                  # file name in assets/
    chassis_geom: str         # the geom that collides with obstacles and pedestrians
    camera: str               # forward RGB(-D) camera
    v_max: float              # m/s
    w_max: float              # rad/s
    footprint_radius: float   # circle around the chassis, for the expert's clearance

    def spec(self) -> mujoco.MjSpec:
        return load_spec(assets_dir() / self.xml, self.required())

    @abc.abstractmethod
    def required(self) -> dict[str, tuple[str, ...]]: ...

    @abc.abstractmethod
    def init_qpos(self, model: mujoco.MjModel, xy: jax.Array, yaw: jax.Array) -> jax.Array:
        """Joint positions for the robot standing at ``xy`` with heading ``yaw``."""

    @abc.abstractmethod
    def command(self, v: jax.Array, w: jax.Array) -> jax.Array:
        """Actuator controls ``[nu]`` tracking body velocity ``v`` and yaw rate ``w``."""

    # -- control over a navigation step: the defaults hold one command for every substep;
    #    a walking robot (envs/robots/walking.py) overrides them with its locomotion policy
    physics_dt: float | None = None     # None: the env's physics_dt
    hold_substeps: int | None = None    # substeps per control decision; None: the whole step
    # whether ``control`` reads what MuJoCo's forward pass derives (sensors, body frames) from
    # the state it is given: if not, a reset computes only the camera pose (the first step's
    # forward pass recomputes the rest from qpos / qvel), a fraction of the compile time
    reads_derived: bool = False

    def finish_spec(self, spec: mujoco.MjSpec) -> None:
        """Add to the scene's spec once the floor exists (e.g. foot-floor pairs)."""
        del spec

    def bind(self, model: mujoco.MjModel) -> None:
        """Read indices from the compiled scene model."""
        del model

    def control_state(self) -> dict:
        """What the controller carries from one decision to the next (none)."""
        return {}

    def control(self, data, v: jax.Array, w: jax.Array, state: dict):
        """One control decision -> (actuator controls ``[nu]``, new state)."""
        return self.command(v, w), state

    def fell(self, data) -> jax.Array:
        """Whether the robot has fallen (a terminal failure); a base on wheels cannot."""
        return jp.zeros((), bool)

    def pose(self, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Root ``xy [2]`` and ``yaw []`` from a free joint at qpos[0:7]."""
        q = qpos[3:7]
        yaw = jp.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
        return qpos[:2], yaw
