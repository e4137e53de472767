"""MJX sidewalk navigation environments.

    import envs
    env = envs.make("sidewalk-wheeled", task="obstacle", camera={"height": 32})
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))

``make`` returns the pure, unbatched env; wrap it with ``envs.wrappers.wrap_for_training``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from envs.config import TASKS, EnvConfig


def __getattr__(name: str):
    # lazy: envs.robots imports jax and mujoco, and `envs.typed_config` (the config library
    # that s2e_jax.config re-exports) must import without them (CLI start-up)
    if name in ("RobotModelError", "assets_dir"):
        from envs.robots import base

        return getattr(base, name)
    raise AttributeError(f"module 'envs' has no attribute {name!r}")


_REGISTRY: dict[str, dict[str, Any]] = {
    "sidewalk-wheeled": {"robot": "wheeled"},
    "sidewalk-quadruped": {"robot": "quadruped"},
    "sidewalk-humanoid": {"robot": "humanoid"},
}
# joystick locomotion (envs/locomotion.py): name -> LocomotionConfig overrides
_LOCOMOTION: dict[str, str] = {"go2-joystick": "quadruped", "g1-joystick": "humanoid"}


def names() -> list[str]:
    """Registered environment names."""
    return sorted([*_REGISTRY, *_LOCOMOTION])


def config_for(name: str, **overrides: Any):
    """The resolved config of a registered env plus keyword overrides (nested as dicts):
    an ``EnvConfig`` for the sidewalk envs, a ``LocomotionConfig`` for the joystick envs."""
    from envs import typed_config as config_lib

    if name in _LOCOMOTION:
        from envs import locomotion

        base = locomotion.HUMANOID_DEFAULTS if _LOCOMOTION[name] == "humanoid" else {}
        cfg = config_lib.from_dict(locomotion.LocomotionConfig, base)
        for key, value in _flatten(overrides):
            cfg = config_lib.replace(cfg, key, value)
        return cfg
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r} (known: {', '.join(names())})")
    cfg = config_lib.from_dict(EnvConfig, _REGISTRY[name])
    for key, value in _flatten(overrides):
        cfg = config_lib.replace(cfg, key, value)
    return cfg


def _flatten(d: dict[str, Any], prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        elif dataclasses.is_dataclass(v):
            yield from _flatten(dataclasses.asdict(v), f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def make(name: str, **overrides: Any):
    """Build a registered env, e.g. ``make("sidewalk-wheeled", task="obstacle")``."""
    from envs.locomotion import JoystickEnv, LocomotionConfig
    from envs.sidewalk import SidewalkEnv

    if isinstance(name, LocomotionConfig):
        return JoystickEnv(name)
    if isinstance(name, str) and name in _LOCOMOTION:
        return JoystickEnv(config_for(name, **overrides))
    cfg = name if isinstance(name, EnvConfig) else config_for(name, **overrides)
    return SidewalkEnv(cfg)


__all__ = ["TASKS", "EnvConfig", "RobotModelError", "assets_dir", "config_for", "make", "names"]
