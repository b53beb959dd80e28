"""Kobuki base: protocol codec, streaming parser, odometry, serial driver and device emulator."""

from sli.drivers.kobuki.codec import CommandFrame, Feedback
from sli.drivers.kobuki.commands import base_control, body_velocity
from sli.drivers.kobuki.decode import decode_bytes
from sli.drivers.kobuki.driver import (
    DeviceInfo,
    FirmwareRefused,
    KobukiConfig,
    KobukiDriver,
    KobukiError,
    LinkStatus,
    RawTap,
)
from sli.drivers.kobuki.odometry import KobukiOdometry
from sli.drivers.kobuki.parser import FrameParser, ParserCounters, command_parser, feedback_parser

__all__ = [
    "CommandFrame",
    "DeviceInfo",
    "Feedback",
    "FirmwareRefused",
    "FrameParser",
    "KobukiConfig",
    "KobukiDriver",
    "KobukiError",
    "KobukiOdometry",
    "LinkStatus",
    "ParserCounters",
    "RawTap",
    "base_control",
    "body_velocity",
    "command_parser",
    "decode_bytes",
    "feedback_parser",
]
