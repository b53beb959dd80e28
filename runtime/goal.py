"""Navigation goals: parsing `--goal x,y[,yaw]`, validation, and the goal-reached test.

Goals are in the odometry frame (m, rad). A goal is rejected, never driven to, when it is not
finite or lies farther than `max_distance` from the robot.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from sli.spec import GOAL_TOLERANCE, wrap_angle

DEFAULT_MAX_DISTANCE = 20.0  # m
YAW_TOLERANCE = 0.3  # rad, only for goals with a yaw


class GoalError(ValueError):
    """A goal that must not be driven to; the message is one line for users."""


class Goal(NamedTuple):
    """x, y (m) and an optional yaw (rad), odometry frame. A tuple, so ObservationBuilder takes
    it as it is."""

    x: float
    y: float
    yaw: float | None = None

    def __str__(self) -> str:
        yaw = "" if self.yaw is None else f", yaw {self.yaw:.3f} rad"
        return f"({self.x:.3f}, {self.y:.3f}){yaw}"


def parse_goal(text: str) -> Goal:
    """`x,y` or `x,y,yaw`; GoalError for anything else or a non-finite number."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) not in (2, 3):
        raise GoalError(f"goal must be x,y or x,y,yaw (m, m, rad), got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise GoalError(f"goal values must be numbers, got {text!r}") from None
    return make_goal(*values)


def make_goal(x: float, y: float, yaw: float | None = None) -> Goal:
    """A Goal from numbers (for goals that arrive as JSON); GoalError when not finite."""
    raw = [x, y] if yaw is None else [x, y, yaw]
    try:
        values = [float(v) for v in raw]
    except (TypeError, ValueError):
        raise GoalError(f"goal values must be numbers, got {raw}") from None
    if not all(math.isfinite(v) for v in values):
        raise GoalError(f"goal values must be finite, got {raw}")
    return Goal(*values)


def check_goal(
    goal: Goal, robot_x: float, robot_y: float, max_distance: float = DEFAULT_MAX_DISTANCE
) -> Goal:
    """The goal itself if the robot may drive to it from (robot_x, robot_y); GoalError else."""
    make_goal(*goal)
    distance = math.hypot(goal.x - robot_x, goal.y - robot_y)
    if not distance <= max_distance:
        raise GoalError(
            f"goal {goal} is {distance:.1f} m from the robot, farther than the"
            f" {max_distance:g} m allowed (--max-goal-distance)"
        )
    return goal


def goal_reached(
    goal: Goal,
    pose: tuple[float, float, float],
    position_tolerance: float = GOAL_TOLERANCE,
    yaw_tolerance: float = YAW_TOLERANCE,
) -> bool:
    """Within `position_tolerance` of the goal, and within `yaw_tolerance` of its yaw when it
    has one."""
    x, y, yaw = pose
    if math.hypot(goal.x - x, goal.y - y) > position_tolerance:
        return False
    if goal.yaw is None:
        return True
    return abs(wrap_angle(goal.yaw - yaw)) <= yaw_tolerance
