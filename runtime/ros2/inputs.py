"""ROS 2 inputs of the runtime, from hostile bytes: everything that comes over the network is
refused with an `InputError` (one line) unless it parses within limits."""

from __future__ import annotations

import math
import zlib
from typing import Any

import numpy as np

from sli.drivers import ros2_types as t
from sli.drivers.base import Tracks
from sli.drivers.ros2_messages import ODOM_FRAME

MAX_GOAL_BYTES = 4096
MAX_PEOPLE_BYTES = 256 * 1024
MAX_PEOPLE = 200
MAX_COORDINATE = 1e4  # m: tracks and goals beyond this are garbage, not far away


class InputError(ValueError):
    """A ROS 2 input that is refused; the message is one line."""


def _decode(data: bytes, typename: str, limit: int) -> Any:
    if len(data) > limit:
        raise InputError(f"{len(data)} bytes, more than {limit}")
    try:
        return t.deserialize(data, typename)
    except Exception as err:  # rosbags raises what its parser hits: all of it means "malformed"
        raise InputError(f"not a CDR {typename.split('/')[-1]} ({type(err).__name__})") from None


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) and abs(v) <= MAX_COORDINATE for v in values)


def parse_goal_pose(data: bytes) -> tuple[float, float, float]:
    """(x, y, yaw) in the odometry frame from a CDR PoseStamped (what RViz's 2D Goal Pose
    sends); the frame must be `odom`, the only one the robot knows."""
    msg = _decode(data, t.POSE_STAMPED, MAX_GOAL_BYTES)
    frame = msg.header.frame_id
    if frame.lstrip("/") != ODOM_FRAME:
        raise InputError(f"goal in frame {frame[:40]!r}, the robot knows only {ODOM_FRAME!r}")
    p, q = msg.pose.position, msg.pose.orientation
    if not _finite(p.x, p.y, p.z, q.x, q.y, q.z, q.w):
        raise InputError("goal pose is not finite or out of range")
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not 0.5 < norm < 1.5:
        raise InputError(f"goal orientation is not a unit quaternion (norm {norm:.3g})")
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    return p.x, p.y, yaw


def parse_people(data: bytes, arrival_ns: int) -> Tracks:
    """Tracks from a CDR people_msgs/People in the odometry frame, stamped on arrival."""
    msg = _decode(data, t.PEOPLE, MAX_PEOPLE_BYTES)
    frame = msg.header.frame_id
    if frame.lstrip("/") != ODOM_FRAME:
        raise InputError(f"people in frame {frame[:40]!r}, the robot knows only {ODOM_FRAME!r}")
    if len(msg.people) > MAX_PEOPLE:
        raise InputError(f"{len(msg.people)} people, more than {MAX_PEOPLE}")
    ids = np.zeros(len(msg.people), np.int64)
    positions = np.zeros((len(msg.people), 2), np.float32)
    velocities = np.zeros((len(msg.people), 2), np.float32)
    for i, person in enumerate(msg.people):
        p, v = person.position, person.velocity
        if not _finite(p.x, p.y, v.x, v.y):
            raise InputError(f"person {i}: position or velocity not finite or out of range")
        name = person.name
        ids[i] = int(name) if name.isdigit() and len(name) < 18 else zlib.crc32(name.encode())
        positions[i] = (p.x, p.y)
        velocities[i] = (v.x, v.y)
    return Tracks(ids=ids, positions=positions, velocities=velocities, stamp_ns=arrival_ns)
