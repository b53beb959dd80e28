"""The ROS 2 settings of `sli-runtime`: `--ros2` and its flags, and the bridge's options."""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field

from sli.runtime.laser import LaserSettings
from sli.runtime.ros2.outputs import OutputSettings

DEFAULT_NODE_NAME = "sli_runtime"


@dataclass(frozen=True)
class Ros2Options:
    domain_id: int = 0
    namespace: str = ""
    node_name: str = DEFAULT_NODE_NAME
    accept_goals: bool = False
    outputs: OutputSettings = field(default_factory=OutputSettings)


def add_ros2_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("ROS 2 over zenoh (docs/ros2.md)")
    group.add_argument(
        "--ros2", action="store_true", help="publish and subscribe as a ROS 2 node (rmw_zenoh)"
    )
    group.add_argument(
        "--ros-domain-id", type=int, metavar="N", help="ROS 2 domain (default: $ROS_DOMAIN_ID or 0)"
    )
    group.add_argument("--ros-namespace", default="", metavar="NS", help="e.g. /robot1")
    group.add_argument("--ros-node-name", default=DEFAULT_NODE_NAME, metavar="NAME")


def domain_id(args: argparse.Namespace) -> int:
    """The flag, else $ROS_DOMAIN_ID, else 0; ValueError with one line when it is not 0..232."""
    value = args.ros_domain_id
    if value is None:
        text = os.environ.get("ROS_DOMAIN_ID", "").strip() or "0"
        if not text.isdigit():
            raise ValueError(f"ROS_DOMAIN_ID={text!r}: use 0..232")
        value = int(text)
    if not 0 <= value <= 232:
        raise ValueError(f"ROS 2 domain id {value}: use 0..232")
    return value


def options_from_args(
    args: argparse.Namespace, laser: LaserSettings, pedestrian_radius: float
) -> Ros2Options:
    return Ros2Options(
        domain_id=domain_id(args),
        namespace=args.ros_namespace,
        node_name=args.ros_node_name,
        accept_goals=args.accept_goals,
        outputs=OutputSettings(laser=laser, pedestrian_radius=pedestrian_radius),
    )
