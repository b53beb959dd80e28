"""Kobuki base: protocol codec, streaming parser, odometry, sans-IO session, serial driver and
device emulator."""

from sli.drivers.kobuki.codec import CommandFrame, Feedback
from sli.drivers.kobuki.commands import base_control, body_velocity
from sli.drivers.kobuki.decode import decode_bytes
from sli.drivers.kobuki.driver import FirmwareRefused, KobukiDriver, KobukiError, LinkStatus, RawTap
from sli.drivers.kobuki.odometry import KobukiOdometry
from sli.drivers.kobuki.parser import FrameParser, ParserCounters, command_parser, feedback_parser
from sli.drivers.kobuki.session import DeviceInfo, KobukiConfig, KobukiOutput, KobukiSession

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
    "KobukiOutput",
    "KobukiSession",
    "LinkStatus",
    "ParserCounters",
    "RawTap",
    "base_control",
    "body_velocity",
    "command_parser",
    "decode_bytes",
    "feedback_parser",
]
