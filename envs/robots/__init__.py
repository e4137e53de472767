"""Robots: everything embodiment-specific (MJCF, command mapping, pose read-out) lives here."""

from envs.robots.base import Robot, RobotModelError
from envs.robots.legged import HumanoidRobot, QuadrupedRobot
from envs.robots.wheeled import WheeledRobot

ROBOTS: dict[str, type[Robot]] = {"wheeled": WheeledRobot, "quadruped": QuadrupedRobot,
                                  "humanoid": HumanoidRobot}


def make_robot(name: str, locomotion: str = "ideal", policy: str = "") -> Robot:
    """The robot ``name``; a legged one with ``locomotion="legged"`` walks on simulated legs
    under a locomotion policy (``policy``: a file, default the shipped one)."""
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r} (known: {', '.join(ROBOTS)})")
    if locomotion == "legged" and name != "wheeled":
        from envs.robots.walking import WalkingRobot  # loads a policy: only when asked

        return WalkingRobot(name, policy)
    return ROBOTS[name]()


__all__ = ["ROBOTS", "HumanoidRobot", "QuadrupedRobot", "Robot", "RobotModelError",
           "WheeledRobot", "make_robot"]
