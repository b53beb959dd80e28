"""Every number of the crowd simulator in one documented dataclass.

`SimParams()` is the paper's set-up (Kobuki robot, 8 ERVO pedestrians, Hokuyo UTM-30LX, 200
control steps of 0.1 s). Change fields with `dataclasses.replace` or, from a command line, with
`apply_overrides(params, ["field=value", ...])`. `validate()` raises ValueError with a one-line
reason; scenario builders and the world call it, so a bad value never starts an episode.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

from sli import spec

SCENARIOS = ("random", "circular", "replay")
ARRIVAL_MODES = ("repick", "stop")
PED_LASER_MODELS = ("legs", "discs")
REPLAY_MODES = ("reactive", "exact")


@dataclass(frozen=True)
class SimParams:
    # --- time ---
    control_period: float = 0.1  # s, one planner decision (paper: 200 steps per episode)
    fine_step: float = 0.01  # s, internal integration step of the robot and collision checks
    ped_period: float = 0.1  # s, pedestrians re-plan (ORCA + ERVO) at this period
    max_steps: int = 200  # control steps before an episode times out

    # --- robot (Kobuki / TurtleBot 2; the defaults are the robot's, `sli.spec.robot`) ---
    robot_radius: float = spec.ROBOT_RADIUS  # m
    v_min: float = spec.V_MIN  # m/s (no reversing: no rear sensors)
    v_max: float = spec.V_MAX  # m/s
    w_max: float = spec.W_MAX  # rad/s, symmetric bound on the yaw rate
    accel_v: float = spec.V_ACCEL  # m/s², speeding up
    decel_v: float = spec.V_DECEL  # m/s², slowing down
    accel_w: float = spec.W_ACCEL  # rad/s², yaw rate growing in magnitude
    decel_w: float = spec.W_DECEL  # rad/s², yaw rate shrinking in magnitude
    goal_tolerance: float = spec.GOAL_TOLERANCE  # m, success when the robot centre is this close
    odom_noise_v: float = 0.0  # relative std of each travelled distance increment
    odom_noise_w: float = 0.0  # relative std of each heading increment

    # --- pedestrians (ORCA + ERVO) ---
    n_pedestrians: int = 8
    ped_radius: float = 0.3  # m (paper)
    ped_max_speed: float = 1.0  # m/s (paper), ORCA's bound before the ERVO push
    ped_pref_speed_min: float = 0.6  # m/s, preferred speed sampled uniformly per pedestrian
    ped_pref_speed_max: float = 1.0  # m/s
    ped_goal_tolerance: float = 0.3  # m, a pedestrian has arrived this close to its goal
    # The paper's regime (L2B): pedestrians do not avoid the robot; only its beep moves them.
    ped_sees_robot: bool = False  # True: the robot is an ORCA agent the pedestrians avoid
    ped_robot_margin: float = 0.1  # m added to the robot's radius in the pedestrians' ORCA
    orca_neighbor_dist: float = 5.0  # m
    orca_max_neighbors: int = 10
    orca_time_horizon: float = 3.0  # s, against other agents
    orca_time_horizon_obst: float = 1.0  # s, against static obstacles
    beep_radius: float = 1.0  # m, ERVO: pedestrians this close to a beeping robot step away
    beep_push: float = 1.0  # m/s, magnitude of the unit push added to their ORCA velocity

    # --- scenario: random ---
    random_arena_size: float = 8.0  # m, side of the square arena centred on the origin
    random_obstacles: int = 4
    random_walls: bool = False  # close the arena with four walls
    random_arrival: str = "repick"  # pedestrians at their goal pick a new one, or "stop"
    obstacle_box_side_min: float = 0.4  # m
    obstacle_box_side_max: float = 1.2  # m
    obstacle_circle_radius_min: float = 0.2  # m
    obstacle_circle_radius_max: float = 0.6  # m
    obstacle_gap: float = 0.8  # m, free gap kept between two obstacles
    spawn_clearance: float = 0.1  # m, extra free space around every spawned body
    robot_ped_spawn_gap: float = 1.0  # m, no pedestrian starts this close to the robot
    robot_goal_dist_min: float = 4.0  # m, straight-line start-to-goal distance (random, replay)
    robot_goal_dist_max: float = 7.0  # m
    robot_yaw_jitter: float = math.pi / 4  # rad, start heading = goal bearing ± this (uniform)

    # --- scenario: circular ---
    circle_radius_min: float = 2.5  # m
    circle_radius_max: float = 4.0  # m
    circular_arrival: str = "stop"  # pedestrians stop on the far side, or "repick" (go back)

    # --- scenario: replay (ETH/UCY `frame ped_id x y` files) ---
    replay_trajectories: str = ""  # path of the trajectory file (required for "replay")
    replay_step_s: float = 0.4  # s between two annotated frames of the file
    # "reactive": recorded pedestrians walk their recorded course as their preferred velocity
    # under ORCA + ERVO (a beep pushes them, then they rejoin it); "exact": the file as it is.
    replay_mode: str = "reactive"
    replay_return_time: float = 1.0  # s, a displaced pedestrian closes its gap to the course
    replay_max_speed: float = 2.5  # m/s, ORCA's bound for replayed pedestrians

    # --- laser: Hokuyo UTM-30LX ---
    laser_beams: int = 1081
    laser_fov: float = math.radians(270.0)  # rad, centred straight ahead
    laser_range_min: float = 0.023  # m
    laser_range_max: float = 30.0  # m
    laser_noise: float = 0.01  # m, Gaussian range noise std (0 = exact)
    laser_period: float = 0.025  # s (40 Hz); the simulated robot refreshes its scan at this rate
    laser_ped_model: str = "legs"  # pedestrians seen as two swinging legs, or as "discs"
    leg_radius: float = 0.08  # m
    leg_spacing: float = 0.2  # m, lateral distance between the two leg centres
    leg_swing: float = 0.15  # m, fore-aft amplitude of a leg while walking
    leg_stride: float = 1.2  # m walked per full gait cycle

    # --- pedestrian tracker ---
    track_range: float = math.inf  # m, pedestrians farther than this are not tracked
    track_noise_pos: float = 0.0  # m, Gaussian std on tracked positions
    track_noise_vel: float = 0.0  # m/s, Gaussian std on tracked velocities
    track_dropout: float = 0.0  # probability that a pedestrian is missing from one report
    track_latency: float = 0.0  # s, tracks describe the world this long ago

    @property
    def fine_per_control(self) -> int:
        return round(self.control_period / self.fine_step)

    @property
    def fine_per_ped(self) -> int:
        return round(self.ped_period / self.fine_step)

    @property
    def episode_duration(self) -> float:
        return self.max_steps * self.control_period

    def validate(self) -> SimParams:
        """Raise ValueError with a one-line reason if any value is unusable; return self."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and math.isnan(value):
                raise ValueError(f"sim parameter {f.name} is NaN")
        positive = [
            "control_period",
            "fine_step",
            "ped_period",
            "robot_radius",
            "v_max",
            "w_max",
            "accel_v",
            "decel_v",
            "accel_w",
            "decel_w",
            "goal_tolerance",
            "ped_radius",
            "ped_max_speed",
            "ped_pref_speed_max",
            "ped_goal_tolerance",
            "orca_neighbor_dist",
            "orca_time_horizon",
            "orca_time_horizon_obst",
            "random_arena_size",
            "obstacle_box_side_min",
            "obstacle_box_side_max",
            "obstacle_circle_radius_min",
            "obstacle_circle_radius_max",
            "circle_radius_min",
            "circle_radius_max",
            "replay_step_s",
            "laser_fov",
            "laser_range_max",
            "laser_period",
            "leg_radius",
            "leg_stride",
            "track_range",
            "robot_goal_dist_max",
        ]
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"sim parameter {name} must be > 0, got {getattr(self, name)!r}")
        non_negative = [
            "v_min",
            "ped_robot_margin",
            "odom_noise_v",
            "odom_noise_w",
            "ped_pref_speed_min",
            "beep_radius",
            "beep_push",
            "obstacle_gap",
            "spawn_clearance",
            "robot_ped_spawn_gap",
            "robot_goal_dist_min",
            "robot_yaw_jitter",
            "laser_range_min",
            "laser_noise",
            "leg_spacing",
            "leg_swing",
            "track_noise_pos",
            "track_noise_vel",
            "track_latency",
        ]
        for name in non_negative:
            if not getattr(self, name) >= 0:
                raise ValueError(f"sim parameter {name} must be >= 0, got {getattr(self, name)!r}")
        counts = {"max_steps": 1, "n_pedestrians": 0, "orca_max_neighbors": 0}
        counts |= {"random_obstacles": 0, "laser_beams": 2}
        for name, low in counts.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"sim parameter {name} must be an integer >= {low}, got {value!r}")
        for name in ("control_period", "ped_period"):
            ratio = getattr(self, name) / self.fine_step
            if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
                raise ValueError(f"sim parameter {name} must be a whole multiple of fine_step")
        ordered = [
            ("v_min", "v_max"),
            ("ped_pref_speed_min", "ped_pref_speed_max"),
            ("ped_pref_speed_max", "ped_max_speed"),
            ("obstacle_box_side_min", "obstacle_box_side_max"),
            ("obstacle_circle_radius_min", "obstacle_circle_radius_max"),
            ("circle_radius_min", "circle_radius_max"),
            ("robot_goal_dist_min", "robot_goal_dist_max"),
            ("laser_range_min", "laser_range_max"),
        ]
        for low, high in ordered:
            if getattr(self, low) > getattr(self, high):
                raise ValueError(f"sim parameter {low} must not exceed {high}")
        if self.laser_fov > 2 * math.pi:
            raise ValueError("sim parameter laser_fov must be at most 2π")
        if not 0.0 <= self.track_dropout <= 1.0:
            raise ValueError("sim parameter track_dropout must be in [0, 1]")
        for name in ("random_arrival", "circular_arrival"):
            if getattr(self, name) not in ARRIVAL_MODES:
                raise ValueError(f"sim parameter {name} must be one of {', '.join(ARRIVAL_MODES)}")
        if self.laser_ped_model not in PED_LASER_MODELS:
            raise ValueError(f"sim parameter laser_ped_model must be one of {PED_LASER_MODELS}")
        if self.replay_mode not in REPLAY_MODES:
            raise ValueError(f"sim parameter replay_mode must be one of {', '.join(REPLAY_MODES)}")
        return self


def apply_overrides(params: SimParams, assignments: list[str]) -> SimParams:
    """Return `params` with `name=value` assignments applied (values parsed as the field's type),
    validated. Raise ValueError naming the bad assignment."""
    by_name = {f.name: f for f in fields(SimParams)}
    changes: dict[str, object] = {}
    for text in assignments:
        name, sep, raw = text.partition("=")
        name, raw = name.strip(), raw.strip()
        if not sep or name not in by_name:
            known = "see docs/simulator.md for the list"
            raise ValueError(f"unknown sim parameter assignment {text!r} ({known})")
        kind = type(getattr(SimParams(), name))
        try:
            changes[name] = _parse_value(kind, raw)
        except ValueError:
            raise ValueError(f"sim parameter {name} expects a {kind.__name__}: {text!r}") from None
    return dataclasses.replace(params, **changes).validate()


def _parse_value(kind: type, raw: str) -> object:
    if kind is bool:
        lowered = raw.lower()
        if lowered in ("1", "true", "yes", "on"):
            return True
        if lowered in ("0", "false", "no", "off"):
            return False
        raise ValueError(raw)
    if kind is int:
        return int(raw)
    if kind is float:
        return float(raw)
    return raw
