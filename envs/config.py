"""Typed configs of the sidewalk environments (defaults: the paper's reward appendix)."""

from __future__ import annotations

import dataclasses
from typing import ClassVar, Literal

Task = Literal["empty", "obstacle", "pedestrian", "both", "mixed"]   # mixed: one per episode
Split = Literal["train", "heldout"]
TASKS: tuple[str, ...] = ("empty", "obstacle", "pedestrian", "both")


@dataclasses.dataclass(frozen=True)
class RewardScales:
    """Scales of the named reward terms (``envs.sidewalk.reward_terms``; paper appendix,
    "Details of Reward function designs"); 0 turns a term off."""

    goal_coarse: float = 1.0        # 1 - tanh(d_g / sigma_coarse)
    goal_fine: float = 1.0          # 1 - tanh(d_g / sigma_fine)
    # R_vel = 1 - cos(v, p_rel) / |p_rel|; as a penalty (negative scale) it favours alignment.
    vel_align: float = -0.1
    arrival: float = 2000.0         # sparse, terminates
    obstacle_proximity: float = -0.001   # x clip(1 / (d_o + 1e-5), proximity_clip)
    collision: float = -200.0       # sparse, terminates in training mode
    offwalk: float = -10.0          # leaving the walkable area, terminates
    trajectory: float = -0.00005    # x distance to the reference path
    heading: float = -0.005         # x sum_t |d theta_t| over the step's physics substeps


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """The reward: term ``scales`` and the terms' shape parameters."""

    # a config saved before the scales had their own section (config.json of older runs)
    # names them at this level: typed_config moves them under ``scales``
    MOVED: ClassVar[dict[str, str]] = {f.name: f"scales.{f.name}"
                                       for f in dataclasses.fields(RewardScales)}

    scales: RewardScales = RewardScales()
    sigma_coarse: float = 10.0      # goal_coarse = 1 - tanh(d_g / sigma_coarse), metres
    sigma_fine: float = 2.0         # goal_fine = 1 - tanh(d_g / sigma_fine), metres
    proximity_clip: float = 20.0    # obstacle_proximity = min(1 / d_o, proximity_clip)


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """Capacities and sampling ranges of the procedural scenes (fixed slots, unused hidden)."""

    street_length: float = 70.0
    max_box_obstacles: int = 12      # bins, benches, planters, barriers
    max_round_obstacles: int = 18    # bollards, hydrants, poles, cones
    max_pedestrians: int = 8
    obstacles_min: int = 8           # active obstacles in the obstacle/both tasks
    obstacles_max: int = 30
    pedestrians_min: int = 3         # active pedestrians in the pedestrian/both tasks
    pedestrians_max: int = 8
    goal_distance: tuple[float, float] = (5.0, 30.0)
    crossing_prob: float = 0.25      # start and goal on opposite sides, via the crosswalk
    path_points: int = 32            # reference global path waypoints
    # visual styles of the train split: "narrow" (grey / beige concrete, brick or stucco),
    # "wide" (any colours outside the held-out palettes, wider tiles, a light gain), or
    # "mixed" (each world narrow or wide, even odds); the held-out split is the same always
    train_styles: Literal["narrow", "wide", "mixed"] = "narrow"
    # train split only: each obstacle colour whose Rec. 601 luma lies closer than this to the
    # paving's is mixed with white or black until it differs by exactly this (0: off); the
    # held-out split is never changed (experiments/obstacle_contrast.py measures the effect)
    obstacle_luma_min: float = 0.0
    # pedestrian motion: "scripted" (constant velocity, bouncing in a box, blind to the robot)
    # or "reactive" (a social-force model around the scripted velocity: they avoid each
    # other, the robot and obstacles; envs/scene.py: move_pedestrians_reactive)
    pedestrians: Literal["scripted", "reactive"] = "scripted"

    def __post_init__(self):
        if not 0.0 <= self.obstacle_luma_min <= 0.5:
            from envs.typed_config import ConfigError

            raise ConfigError(f"scene.obstacle_luma_min: {self.obstacle_luma_min} is not in "
                              "[0, 0.5] (a luma difference)")


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    height: int = 64
    width: int = 64
    fov_deg: float = 90.0
    history: int = 10                # past frames at 5 Hz, plus the current one
    depth: bool = True
    max_depth: float = 30.0
    # Mount jitter (a training-data lever, issue 19): each episode draws a camera height
    # offset uniform in +-mount_height_jitter (m) and a pitch offset uniform in
    # +-mount_pitch_jitter_deg (about the camera's right axis), kept for the whole episode and
    # used for the goal image too. 0 (the default, and every evaluation) is the robot's mount.
    mount_height_jitter: float = 0.0
    mount_pitch_jitter_deg: float = 0.0
    # rays are tested against only the k nearest slots of each kind (boxes, round obstacles,
    # pedestrians) whose bounding spheres meet the camera's view frustum, picked per frame
    # (envs/render.py: cull); the frame is the same (up to float rounding) whenever no more
    # than k of a kind are in view, else the farthest in view are left out. 0: every slot
    # (the default: evaluation, data collection); RL training uses TRAINING_RENDER_NEAREST
    render_nearest: int = 0


# render_nearest of RL training (finetune.env) and of `s2e bench env`, which times that env:
# 2.05x the render of every slot at 8k worlds on an H200 (BENCHMARKS.md, 2026-12-23)
TRAINING_RENDER_NEAREST = 8


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """One sidewalk navigation environment: robot, task, layout split, camera, rewards."""

    robot: Literal["wheeled", "quadruped", "humanoid"] = "wheeled"
    # legged robots: "legged" simulates the legs under a walking policy (envs/robots/
    # walking.py; `locomotion_policy` a file, default the one in assets/locomotion/),
    # "ideal" a planar base tracking the command (fast; ablations and CPU tests)
    locomotion: Literal["ideal", "legged"] = "ideal"
    locomotion_policy: str = ""
    task: Task = "both"
    split: Split = "train"
    mode: Literal["train", "eval"] = "train"   # eval: collisions counted, not terminal
    control_dt: float = 0.2          # one navigation step, 5 Hz
    physics_dt: float = 0.02
    # the chassis is tested for contact against only the k nearest slots of each kind (boxes,
    # round obstacles, pedestrians), picked at the start of every navigation step from the
    # robot's and pedestrians' positions; 0 tests every slot (the reference path, 2.5x slower
    # physics on a CPU; tests/test_envs.py compares the two)
    contact_nearest: int = 4
    episode_steps: int = 250         # time-out (truncation) at 50 s
    horizon: int = 10                # waypoints per action, 0.2 s apart
    pd_index: int = 1                # waypoint the PD controller tracks (0-based)
    goal_radius: float = 1.0
    # the goal the policy sees (point and image): False, the episode's goal; True, the next
    # waypoint of the planned route (its turns onto and off the crosswalk, then the goal;
    # scene.route_waypoints), switched once the robot's progress along the path is within
    # goal_radius of it: the paper's local navigation between consecutive waypoints, chained
    # along a planner's route. Success, rewards and metrics still read the episode's goal.
    route_goals: bool = False
    max_collisions: int = 3          # eval success needs fewer than this many collisions
    scene: SceneConfig = SceneConfig()
    camera: CameraConfig = CameraConfig()
    reward: RewardConfig = RewardConfig()
