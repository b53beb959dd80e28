"""The ROS 2 settings of `sli-runtime`: `--ros2` and its flags, the bridge's options and what
every output of `outputs` shows. Light to import: the CLI reads it before it knows whether ROS 2
is asked for."""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field

from sli.options.numbers import integer
from sli.runtime.laser import LaserSettings

DEFAULT_NODE_NAME = "sli_runtime"
MAX_DOMAIN_ID = 232  # the highest domain id ROS 2 allows (its DDS port mapping on Linux)


@dataclass(frozen=True)
class OutputSettings:
    """The laser's frame and mount, the markers' size and each topic's rate."""

    laser: LaserSettings = field(default_factory=LaserSettings)
    pedestrian_radius: float = 0.3  # the markers' size: the observation's disk
    scan_hz: float = 40.0  # a UTM-30LX scans at 40 Hz: every scan
    odom_hz: float = 30.0  # /odom and /tf
    cmd_vel_hz: float = 30.0
    people_hz: float = 10.0
    beep_idle_hz: float = 2.0  # `false` this often; `true` on every beeping tick
    map_hz: float = 2.0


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
        "--ros-domain-id",
        type=integer(0, MAX_DOMAIN_ID),
        metavar="N",
        help="ROS 2 domain (default: $ROS_DOMAIN_ID or 0)",
    )
    group.add_argument("--ros-namespace", default="", metavar="NS", help="e.g. /robot1")
    group.add_argument("--ros-node-name", default=DEFAULT_NODE_NAME, metavar="NAME")


def domain_id(args: argparse.Namespace) -> int:
    """The flag, else $ROS_DOMAIN_ID, else 0; ValueError with one line when it is out of range."""
    value = args.ros_domain_id
    if value is None:
        text = os.environ.get("ROS_DOMAIN_ID", "").strip() or "0"
        if not text.isdigit():
            raise ValueError(f"ROS_DOMAIN_ID={text!r}: use 0..{MAX_DOMAIN_ID}")
        value = int(text)
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise ValueError(f"ROS 2 domain id {value}: use 0..{MAX_DOMAIN_ID}")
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
