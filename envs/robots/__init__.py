"""Robots: everything embodiment-specific (MJCF, command mapping, pose read-out) lives here."""

from envs.robots.base import Robot, RobotModelError
from envs.robots.legged import HumanoidRobot, QuadrupedRobot
from envs.robots.wheeled import WheeledRobot

ROBOTS: dict[str, type[Robot]] = {"wheeled": WheeledRobot, "quadruped": QuadrupedRobot,
                                  "humanoid": HumanoidRobot}


def make_robot(name: str) -> Robot:
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r} (known: {', '.join(ROBOTS)})")
    return ROBOTS[name]()


__all__ = ["ROBOTS", "HumanoidRobot", "QuadrupedRobot", "Robot", "RobotModelError",
           "WheeledRobot", "make_robot"]
