"""The ROS 2 profile of an sli recording (format 2): what `sli-runtime --record` writes.

Readings and the loop's outputs are ROS 2 messages in CDR with `ros2msg` schemas, so that
Foxglove and `ros2 bag` read them as they read any ROS 2 MCAP file (docs/recording.md lists the
topics). Log times are UNIX-epoch nanoseconds: the recorder moves its host clock stamps onto the
wall clock by one offset taken when the file is created; each message's `publish_time` keeps the
original host stamp. Every channel is CDR, so that `ros2 bag` plays the file: what format 1
writes as raw bytes or JSON (device bytes, safety inputs, the loop's state and events) is
wrapped in `std_msgs/msg/UInt8MultiArray` or `std_msgs/msg/String` (the JSON text), with the
original encoding and schema name in the channel's metadata (`encoding`, `schema`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sli.drivers import ros2_messages as m
from sli.drivers import ros2_types as t
from sli.drivers.base import Odometry, Scan
from sli.drivers.recording_format import JSON_ENCODING, RAW_ENCODING

PROFILE = "ros2"
FORMAT_VERSION = "2"
CDR_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"

TOPIC_TF_STATIC = "/tf_static"
TOPIC_CMD_VEL = "/cmd_vel"
TOPIC_GOAL = "/goal"
TOPIC_BEEP = "/sli/beep"
TOPIC_PEOPLE = "/sli/people"
TOPIC_PEOPLE_MARKERS = "/sli/people_markers"
TOPIC_SENSOR_MAP = "/sli/sensor_map"


def schema(typename: str) -> bytes:
    return t.msgdef(typename).encode()


def encode(msg: Any) -> bytes:
    return t.serialize(msg, msg.__msgtype__)


def scan_message(scan: Scan, epoch_ns: int, laser_frame: str) -> Any:
    return m.laser_scan(scan, epoch_ns, laser_frame)


def odometry_messages(odom: Odometry, epoch_ns: int) -> tuple[Any, Any]:
    """`/odom` and its `/tf` (odom → base_footprint → base_link; the laser is on `/tf_static`)."""
    return m.odometry(odom, epoch_ns), m.tf_message(m.odometry_transforms(odom, epoch_ns))


def static_transforms(epoch_ns: int, laser_frame: str, mount: tuple[float, float, float]) -> Any:
    return m.tf_message([m.mount_transform(epoch_ns, laser_frame, mount)])


def goal_message(goal: tuple[float, float, float | None], epoch_ns: int) -> Any:
    yaw = goal[2] if goal[2] is not None and math.isfinite(goal[2]) else 0.0
    return t.message(
        t.POSE_STAMPED, header=m.header(epoch_ns, m.ODOM_FRAME), pose=m.pose(goal[0], goal[1], yaw)
    )


WRAPPERS = {RAW_ENCODING: "std_msgs/msg/UInt8MultiArray", JSON_ENCODING: "std_msgs/msg/String"}


def wrap(encoding: str, data: bytes) -> tuple[bytes, str]:
    """(CDR bytes, ROS 2 type) holding `data` of format 1's `encoding` unchanged."""
    typename = WRAPPERS.get(encoding)
    if typename == "std_msgs/msg/String":
        msg = t.message(typename, data=data.decode())
    elif typename is not None:
        layout = t.message("std_msgs/msg/MultiArrayLayout", dim=[], data_offset=0)
        msg = t.message(typename, layout=layout, data=np.frombuffer(data, np.uint8))
    else:
        raise ValueError(f"no ROS 2 wrapper for encoding {encoding!r}")
    return t.serialize(msg, typename), typename


def unwrap(data: bytes, typename: str) -> bytes:
    """The bytes that `wrap` wrapped; ValueError if `data` is not such a message."""
    try:
        msg = t.deserialize(data, typename)
    except Exception as err:  # rosbags raises what its parser hits on a damaged message
        raise ValueError(f"damaged {typename} message ({type(err).__name__})") from None
    if typename == "std_msgs/msg/String":
        return msg.data.encode()
    return bytes(msg.data)


# ----------------------------------------------------------------------------- reading back


def scan_from_message(msg: Any) -> Scan:
    """A Scan from a LaserScan: +inf stays "no return", NaN, -inf and readings outside
    [range_min, range_max] become invalid (NaN), as REP-117 reads them."""
    ranges = np.array(msg.ranges, np.float32)
    no_return = np.isposinf(ranges)
    with np.errstate(invalid="ignore"):
        ranges[~np.isfinite(ranges) | (ranges < msg.range_min) | (ranges > msg.range_max)] = np.nan
    ranges[no_return] = np.inf
    n = len(ranges)
    angles = (msg.angle_min + msg.angle_increment * np.arange(n)).astype(np.float32)
    return Scan(ranges, angles, _stamp_ns(msg.header.stamp), msg.range_min, msg.range_max)


def odometry_from_message(msg: Any) -> Odometry:
    pose, twist = msg.pose.pose, msg.twist.twist
    q = pose.orientation
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    return Odometry(
        pose.position.x,
        pose.position.y,
        yaw,
        twist.linear.x,
        twist.angular.z,
        _stamp_ns(msg.header.stamp),
    )


def decode(data: bytes, typename: str) -> Any:
    return t.deserialize(data, typename)


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
