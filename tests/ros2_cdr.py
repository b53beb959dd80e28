"""ROS 2 messages for the tests' inputs, serialised by rosbags' own Jazzy store, as a ROS 2 node
would send them (independently of the runtime's encoder)."""

from __future__ import annotations

from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)


def pose_stamped(x: float, y: float, frame: str = "odom") -> bytes:
    """What RViz's "2D Goal Pose" sends: a PoseStamped, facing +x."""
    t = STORE.types
    msg = t["geometry_msgs/msg/PoseStamped"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=1_800_000_000, nanosec=0), frame_id=frame
        ),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    return bytes(STORE.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
