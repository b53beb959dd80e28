"""The ROS 2 message types the runtime speaks, from rosbags' Jazzy type store.

rosbags serialises and parses CDR and computes REP-2016 type hashes (RIHS01) in pure Python, so
the robot needs no ROS install. `people_msgs` is not in the store: its two messages are
registered here from their published definitions (wg-perception/people, ROS 2 branch), which
also gives their type hash.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TWIST = "geometry_msgs/msg/Twist"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
BOOL = "std_msgs/msg/Bool"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
PEOPLE = "people_msgs/msg/People"

_PEOPLE_MSGS = {
    "people_msgs/msg/Person": (
        "string name\n"
        "geometry_msgs/Point position\n"
        "geometry_msgs/Point velocity\n"
        "float64 reliability\n"
        "string[] tagnames\n"
        "string[] tags\n"
    ),
    PEOPLE: "std_msgs/Header header\npeople_msgs/Person[] people\n",
}


@cache
def typestore() -> Typestore:
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in _PEOPLE_MSGS.items():
        store.register(get_types_from_msg(text, name))
    return store


def dds_name(typename: str) -> str:
    """`sensor_msgs/msg/LaserScan` -> `sensor_msgs::msg::dds_::LaserScan_`, the type name that
    rmw_zenoh puts in keys and tokens."""
    package, kind, name = typename.split("/")
    return f"{package}::{kind}::dds_::{name}_"


@cache
def type_hash(typename: str) -> str:
    return typestore().hash_rihs01(typename)


@cache
def msgdef(typename: str) -> str:
    """The `ros2msg` schema text of `typename` with its dependencies (MCAP ROS 2 profile)."""
    return typestore().generate_msgdef(typename, ros_version=2)[0]


def message(typename: str, **fields: Any) -> Any:
    return typestore().types[typename](**fields)


def serialize(msg: Any, typename: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, typename))


def deserialize(data: bytes, typename: str) -> Any:
    return typestore().deserialize_cdr(data, typename)
