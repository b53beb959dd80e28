"""`sli-runtime --config robot.toml`: one TOML file for every runtime option.

Each key of the file names one setting (`[section] key`, table `KEYS`); most are the settings
of a command-line flag, a few exist only here (safety limits, device timeouts, the laser's
mount pose). Flags given on the command line override the file, lists included (`--listen`
given replaces the file's `listen`). Kobuki and Hokuyo keys use the parameter names of
kobuki_ros and urg_node where those exist. `--print-config` prints the effective settings in
the same format, so its output is a valid file. A key that is unknown, of the wrong type or out
of range is a `ConfigError` naming the key (exit 2 in the CLI).
"""

from __future__ import annotations

import argparse
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A configuration file cannot be used; the message is one line naming the key."""


@dataclass(frozen=True)
class Key:
    section: str
    name: str
    dest: str  # the argparse destination (or a config-only setting of that name)
    kind: type  # str, Path, bool, int, float or list (of strings)
    default: Any = None  # for config-only settings; flags take theirs from the parser
    # Bounds of the settings that exist only here; a flag's own type checks its key's value.
    low: float | None = None  # inclusive bounds for numbers
    high: float | None = None
    positive: bool = False  # numbers: strictly > 0
    choices: tuple[str, ...] = ()
    invert: bool = False  # a `--no-x` flag: the file says `enabled = true`

    @property
    def label(self) -> str:
        return f"[{self.section}] {self.name}"


_PI = math.pi
KEYS: tuple[Key, ...] = (
    # runtime
    Key("runtime", "robot", "robot", str, choices=("sim", "kobuki", "replay")),
    Key("runtime", "model", "model", Path),
    Key("runtime", "rate", "rate", float),
    Key("runtime", "duration", "duration", float),
    Key("runtime", "realtime", "realtime", bool),
    Key("runtime", "cpu", "cpu", int),
    Key("runtime", "stats_json", "stats_json", Path),
    Key("runtime", "record", "record", Path),
    Key("runtime", "quiet", "quiet", bool),
    # simulator and replay
    Key("simulator", "scenario", "scenario", str, choices=("random", "circular", "replay")),
    Key("simulator", "trajectories", "trajectories", Path),
    Key("simulator", "episodes", "episodes", int),
    Key("simulator", "seed", "seed", int),
    Key("simulator", "fast", "fast", bool),
    Key("replay", "file", "replay", Path),
    # navigation
    Key("navigation", "goal", "goal", str),
    Key("navigation", "accept_goals", "accept_goals", bool),
    Key("navigation", "max_goal_distance", "max_goal_distance", float),
    Key("navigation", "interaction", "interaction", str),
    Key("navigation", "beep_threshold", "beep_threshold", float),
    Key("navigation", "beep_hysteresis", "beep_hysteresis", float),
    Key("navigation", "beep_interval", "beep_interval", float),
    Key(
        "navigation",
        "pedestrians",
        "pedestrians",
        str,
        choices=("sim", "laser", "zenoh", "ros2", "none"),
    ),
    Key("navigation", "leg_classifier", "leg_classifier", str),
    # safety: the timeouts are flags too, the limits live only here
    Key("safety", "scan_timeout", "scan_timeout", float),
    Key("safety", "odom_timeout", "odom_timeout", float),
    Key("safety", "tracks_timeout", "tracks_timeout", float),
    Key("safety", "v_max", "safety_v_max", float, 0.6, low=0.0, high=0.6),
    Key("safety", "w_max", "safety_w_max", float, 0.9, low=0.0, high=0.9),
    Key("safety", "v_accel", "safety_v_accel", float, 0.5, positive=True, high=5.0),
    Key("safety", "v_decel", "safety_v_decel", float, 0.6, positive=True, high=5.0),
    Key("safety", "w_accel", "safety_w_accel", float, 3.5, positive=True, high=20.0),
    Key("safety", "w_decel", "safety_w_decel", float, 4.2, positive=True, high=20.0),
    Key("safety", "contact_clear_hold", "safety_contact_clear_hold", float, 1.0, low=0.0),
    Key("safety", "battery_stop_v", "safety_battery_stop_v", float, 13.2, low=0.0, high=20.0),
    Key("safety", "battery_warn_v", "safety_battery_warn_v", float, 14.0, low=0.0, high=20.0),
    # Kobuki (kobuki_ros names)
    Key("kobuki", "device_port", "kobuki_port", str),
    Key("kobuki", "cmd_vel_timeout", "kobuki_cmd_vel_timeout", float, 0.25, positive=True),
    # Hokuyo (urg_node names)
    Key("hokuyo", "serial_port", "hokuyo_port", str),
    Key("hokuyo", "laser_frame_id", "laser_frame_id", str, "laser"),
    Key("hokuyo", "angle_min", "laser_angle_min", float, -_PI, low=-_PI, high=_PI),
    Key("hokuyo", "angle_max", "laser_angle_max", float, _PI, low=-_PI, high=_PI),
    Key("hokuyo", "cluster", "laser_cluster", int, 1, low=1, high=99),
    Key("hokuyo", "skip", "laser_skip", int, 0, low=0, high=9),
    # where the laser sits on the base (base_link frame, REP-103)
    Key("laser_mount", "x", "laser_x", float, 0.0, low=-1.0, high=1.0),
    Key("laser_mount", "y", "laser_y", float, 0.0, low=-1.0, high=1.0),
    Key("laser_mount", "yaw", "laser_yaw", float, 0.0, low=-_PI, high=_PI),
    # telemetry and zenoh
    Key("telemetry", "enabled", "no_telemetry", bool, invert=True),
    Key("telemetry", "robot_id", "robot_id", str),
    Key("zenoh", "config", "zenoh_config", Path),
    Key("zenoh", "listen", "listen", list),
    Key("zenoh", "connect", "connect", list),
    Key("zenoh", "multicast", "no_multicast", bool, invert=True),
    # ROS 2 over zenoh (docs/ros2.md)
    Key("ros2", "enabled", "ros2", bool),
    Key("ros2", "domain_id", "ros_domain_id", int),
    Key("ros2", "namespace", "ros_namespace", str),
    Key("ros2", "node_name", "ros_node_name", str),
    # the Foxglove live view (docs/ros2.md)
    Key("foxglove", "enabled", "foxglove", bool),
    Key("foxglove", "host", "foxglove_host", str),
    Key("foxglove", "port", "foxglove_port", int),
)
CONFIG_ONLY = {key.dest: key.default for key in KEYS if key.default is not None}
_BY_SECTION: dict[str, dict[str, Key]] = {}
for _key in KEYS:
    _BY_SECTION.setdefault(_key.section, {})[_key.name] = _key
_BY_DEST = {key.dest: key for key in KEYS}


def load(path: Path, parser: argparse.ArgumentParser) -> dict[str, Any]:
    """The file's settings, dest -> value (booleans of `invert` keys already inverted). A value
    whose flag has a type passes that type's checks too: a file allows nothing that the
    command line refuses."""
    try:
        with open(path, "rb") as file:
            document = tomllib.load(file)
    except OSError as err:
        raise ConfigError(f"config {path}: {err.strerror or err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config {path}: {err}") from None
    values: dict[str, Any] = {}
    for section, table in document.items():
        if not isinstance(table, dict):
            raise ConfigError(f"config {path}: top-level key {section}: settings go in sections")
        known = _BY_SECTION.get(section)
        if known is None:
            raise ConfigError(f"config {path}: unknown section [{section}]")
        for name, raw in table.items():
            key = known.get(name)
            if key is None:
                raise ConfigError(f"config {path}: unknown key [{section}] {name}")
            try:
                value = _checked(key, raw)
            except ValueError as err:
                raise ConfigError(f"config {path}: {key.label}: {err}") from None
            values[key.dest] = (not value) if key.invert else value
    types = {action.dest: action.type for action in parser._actions if callable(action.type)}
    for dest, value in values.items():
        flag_type = types.get(dest)
        if flag_type is None:
            continue
        try:
            for item in value if isinstance(value, list) else [value]:
                flag_type(str(item))
        except (ValueError, argparse.ArgumentTypeError) as err:
            raise ConfigError(f"config {path}: {_BY_DEST[dest].label}: {err}") from None
    return values


def _checked(key: Key, raw: Any) -> Any:
    kind = key.kind
    if kind is bool:
        if not isinstance(raw, bool):
            raise ValueError(f"must be true or false, got {_shown(raw)}")
        return raw
    if kind in (str, Path):
        if not isinstance(raw, str) or not raw:
            raise ValueError(f"must be a non-empty string, got {_shown(raw)}")
        if key.choices and raw not in key.choices:
            raise ValueError(f"must be one of {', '.join(key.choices)}, got {raw!r}")
        return Path(raw) if kind is Path else raw
    if kind is list:
        if not isinstance(raw, list) or not all(isinstance(item, str) and item for item in raw):
            raise ValueError(f"must be a list of strings, got {_shown(raw)}")
        return list(raw)
    if (
        isinstance(raw, bool)
        or not isinstance(raw, int | float)
        or (kind is int and not isinstance(raw, int))
    ):
        raise ValueError(
            f"must be {'an integer' if kind is int else 'a number'}, got {_shown(raw)}"
        )
    if not math.isfinite(raw):
        raise ValueError(f"must be finite, got {raw}")
    if key.positive and not raw > 0:
        raise ValueError(f"must be > 0, got {raw}")
    if (key.low is not None and raw < key.low) or (key.high is not None and raw > key.high):
        low = "-inf" if key.low is None else f"{key.low:g}"
        high = "inf" if key.high is None else f"{key.high:g}"
        raise ValueError(f"must be in [{low}, {high}], got {raw}")
    return kind(raw)


def _shown(raw: Any) -> str:
    if isinstance(raw, dict):
        return "a table"
    return repr(raw)


def apply(
    args: argparse.Namespace,
    file_values: dict[str, Any],
    explicit: set[str],
) -> argparse.Namespace:
    """`args` with the file's settings for every dest not given on the command line, and the
    defaults of the config-only settings."""
    for dest, default in CONFIG_ONLY.items():
        if not hasattr(args, dest):
            setattr(args, dest, default)
    for dest, value in file_values.items():
        if dest not in explicit:
            setattr(args, dest, value)
    return args


def explicit_dests(parser: argparse.ArgumentParser, argv: Sequence[str]) -> set[str]:
    """The destinations that `argv` sets itself (not from a default)."""
    saved = {action: action.default for action in parser._actions}
    try:
        for action in parser._actions:
            action.default = argparse.SUPPRESS
        given, _ = parser.parse_known_args(argv)
    finally:
        for action, default in saved.items():
            action.default = default
    return set(vars(given))


def effective(args: argparse.Namespace) -> str:
    """The settings in `args` as a TOML document that `load` reads back to the same values."""
    lines = ["# sli-runtime effective configuration (sli-runtime --print-config)"]
    section = None
    for key in KEYS:
        if key.section != section:
            section = key.section
            lines += ["", f"[{section}]"]
        value = getattr(args, key.dest, None)
        if key.invert and value is not None:
            value = not value
        if value is None or value == "" or (key.kind is list and not value):
            lines.append(f"# {key.name} = (not set)")
        else:
            lines.append(f"{key.name} = {_toml(value)}")
    return "\n".join(lines) + "\n"


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(item) for item in value) + "]"
    text = str(value).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{text}"'
