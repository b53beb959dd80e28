"""The layout of an sli recording (an MCAP file): topics, schemas and the JSON form of readings.

One place for the contract between the writer (`recording.py`), the importers and the replay
robot. Raw device bytes travel as they came off the wire (`RAW_ENCODING`, no schema) on
`/<device>/raw/rx|tx`; readings are JSON with JSON schemas, Foxglove's own where one fits
(`foxglove.LaserScan`, `foxglove.FrameTransform`), ours (`sli.*`) elsewhere. Times are host
`time.monotonic_ns()` (or the clock of the log an importer read) in MCAP `log_time` and in
each message's `timestamp` (`{sec, nsec}`, as Foxglove's schemas spell it).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from sli.drivers.base import DeviceStatus, Odometry, SafetyInputs, Scan

FORMAT_VERSION = "1"
METADATA_NAME = "sli.recording"  # MCAP metadata record: format version, source, start times

RAW_ENCODING = "application/octet-stream"  # message bytes = exactly the bytes read or written
JSON_ENCODING = "json"
JSON_SCHEMA_ENCODING = "jsonschema"

TOPIC_SCAN = "/scan"
TOPIC_ODOM = "/odom"
TOPIC_TF = "/tf"
TOPIC_SAFETY = "/safety"
TOPIC_DEVICES = "/devices"

ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
LASER_FRAME = "base_link"  # the scan's pose in it is the identity: the laser sits on the axis

# The codec each known device's raw bytes need on replay (channel metadata "protocol").
DEVICE_PROTOCOLS = {"kobuki": "kobuki", "hokuyo": "scip2"}
DIRECTIONS = ("rx", "tx")

RANGE_DECIMALS = 5  # scan ranges in JSON: 10 µm steps, far below any laser's resolution
# Our addition to foxglove.LaserScan: indices of the `ranges` whose null means "nothing within
# range" (+inf in a Scan) rather than an invalid reading (NaN). JSON has neither; a viewer
# that does not know the field draws no point for either, as it should.
NO_RETURN_FIELD = "no_return"


class RecordingError(RuntimeError):
    """A recording cannot be written or read; the message is one line for users."""


def raw_topic(device: str, direction: str) -> str:
    return f"/{device}/raw/{direction}"


# ------------------------------------------------------------------------------ JSON schemas

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
}
_VECTOR3 = {
    "type": "object",
    "title": "foxglove.Vector3",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z")},
}
_QUATERNION = {
    "type": "object",
    "title": "foxglove.Quaternion",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")},
}
_POSE = {
    "type": "object",
    "title": "foxglove.Pose",
    "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
}


def _schema(title: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "description": description, "type": "object", "properties": properties}


SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.LaserScan": _schema(
        "foxglove.LaserScan",
        "A planar laser scan; ranges in m at equally spaced angles from start_angle to "
        "end_angle, null where the sensor gave no valid distance. range_min/range_max "
        "(sensor limits, m) and no_return are sli additions.",
        {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": _POSE,
            "start_angle": {"type": "number"},
            "end_angle": {"type": "number"},
            "ranges": {"type": "array", "items": {"type": ["number", "null"]}},
            "intensities": {"type": "array", "items": {"type": "number"}},
            "range_min": {"type": "number"},
            "range_max": {"type": "number"},
            NO_RETURN_FIELD: {
                "type": "array",
                "items": {"type": "integer", "minimum": 0},
                "description": "indices (ascending) of the null ranges that mean nothing "
                "within range_max (free space); every other null is an invalid reading. "
                "Absent in recordings made before it existed: there every null is invalid.",
            },
        },
    ),
    "foxglove.FrameTransform": _schema(
        "foxglove.FrameTransform",
        "The robot's pose in the odometry frame (odom -> base_link).",
        {
            "timestamp": _TIME,
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": _VECTOR3,
            "rotation": _QUATERNION,
        },
    ),
    "sli.Odometry": _schema(
        "sli.Odometry",
        "Wheel odometry in the odometry frame (REP-103): m, rad, m/s, rad/s.",
        {
            "timestamp": _TIME,
            **{k: {"type": "number"} for k in ("x", "y", "yaw", "v", "omega")},
        },
    ),
    "sli.SafetyInputs": _schema(
        "sli.SafetyInputs",
        "Contact and power state; bit fields in the Kobuki's layout.",
        {
            "timestamp": _TIME,
            "bumper": {"type": "integer"},
            "cliff": {"type": "integer"},
            "wheel_drop": {"type": "integer"},
            "battery_v": {"type": ["number", "null"]},
        },
    ),
    "sli.Devices": _schema(
        "sli.Devices",
        "Link health of each device, and each driver's own counters.",
        {
            "timestamp": _TIME,
            "devices": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "name": {"type": "string"},
                        "connected": {"type": "boolean"},
                        "detail": {"type": "string"},
                    },
                },
            },
            "counters": {"type": "object"},
        },
    ),
}


def schema_bytes(name: str) -> bytes:
    """The JSON schema of `name` (a permissive object schema for names we do not define)."""
    schema = SCHEMAS.get(name) or {"title": name, "type": "object"}
    return json.dumps(schema, separators=(",", ":")).encode()


# ------------------------------------------------------------------------------ encoding


def time_json(stamp_ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def time_ns(value: dict[str, Any]) -> int:
    return int(value["sec"]) * 1_000_000_000 + int(value["nsec"])


def dumps(obj: Any) -> bytes:
    """Compact JSON; NaN and infinities are refused (JSON has none: write None)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def scan_json(scan: Scan, frame_id: str = LASER_FRAME) -> dict[str, Any]:
    """`foxglove.LaserScan` JSON of a Scan: NaN and +inf both become null (JSON has neither),
    the +inf ones listed in `no_return`, so that `scan_from_json` restores them."""
    ranges = np.round(np.asarray(scan.ranges, dtype=np.float64), RANGE_DECIMALS)
    valid = np.isfinite(ranges)
    values: list[float | None] = ranges.tolist()
    if not valid.all():
        for i in np.flatnonzero(~valid).tolist():
            values[i] = None
    angles = scan.angles
    return {
        "timestamp": time_json(scan.stamp_ns),
        "frame_id": frame_id,
        "pose": {
            "position": {"x": 0.0, "y": 0.0, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
        "start_angle": float(angles[0]) if len(angles) else 0.0,
        "end_angle": float(angles[-1]) if len(angles) else 0.0,
        "ranges": values,
        "intensities": [],
        "range_min": float(scan.range_min),
        "range_max": float(scan.range_max),
        NO_RETURN_FIELD: np.flatnonzero(np.isposinf(ranges)).tolist(),
    }


def scan_from_json(msg: dict[str, Any]) -> Scan:
    """A Scan from a `foxglove.LaserScan` message (ours or anyone's): null, NaN-like and
    out-of-limit ranges become NaN, except the nulls that `no_return` lists, which become +inf.
    A message without `no_return` (older recordings, other writers) reads as before: every null
    NaN. A `no_return` index that is out of bounds or names a non-null range is a ValueError."""
    raw = msg["ranges"]
    ranges = np.array([np.nan if r is None else r for r in raw], dtype=np.float32)
    n = len(ranges)
    angles = np.linspace(float(msg["start_angle"]), float(msg["end_angle"]), n).astype(np.float32)
    range_min = float(msg.get("range_min", 0.0))
    range_max = float(msg.get("range_max", math.inf))
    with np.errstate(invalid="ignore"):
        ranges[(ranges < range_min) | (ranges > range_max)] = np.nan
    no_return = msg.get(NO_RETURN_FIELD)
    if no_return is not None:
        ranges[_no_return_indices(no_return, raw)] = np.inf
    return Scan(ranges, angles, time_ns(msg["timestamp"]), range_min, range_max)


def _no_return_indices(indices: Any, raw: list[Any]) -> list[int]:
    if not isinstance(indices, list):
        raise ValueError(f"{NO_RETURN_FIELD} is not a list")
    for i in indices:
        if type(i) is not int or not 0 <= i < len(raw) or raw[i] is not None:
            raise ValueError(f"{NO_RETURN_FIELD} index {i!r} does not name a null range")
    return indices


def odometry_json(odom: Odometry) -> dict[str, Any]:
    return {
        "timestamp": time_json(odom.stamp_ns),
        "x": odom.x,
        "y": odom.y,
        "yaw": odom.yaw,
        "v": odom.v,
        "omega": odom.omega,
    }


def odometry_from_json(msg: dict[str, Any]) -> Odometry:
    return Odometry(
        float(msg["x"]),
        float(msg["y"]),
        float(msg["yaw"]),
        float(msg["v"]),
        float(msg["omega"]),
        time_ns(msg["timestamp"]),
    )


def transform_json(odom: Odometry) -> dict[str, Any]:
    half = 0.5 * odom.yaw
    return {
        "timestamp": time_json(odom.stamp_ns),
        "parent_frame_id": ODOM_FRAME,
        "child_frame_id": BASE_FRAME,
        "translation": {"x": odom.x, "y": odom.y, "z": 0.0},
        "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
    }


def safety_json(safety: SafetyInputs) -> dict[str, Any]:
    return {
        "timestamp": time_json(safety.stamp_ns),
        "bumper": safety.bumper,
        "cliff": safety.cliff,
        "wheel_drop": safety.wheel_drop,
        "battery_v": safety.battery_v,
    }


def safety_from_json(msg: dict[str, Any]) -> SafetyInputs:
    battery = msg.get("battery_v")
    return SafetyInputs(
        bumper=int(msg["bumper"]),
        cliff=int(msg["cliff"]),
        wheel_drop=int(msg["wheel_drop"]),
        battery_v=None if battery is None else float(battery),
        stamp_ns=time_ns(msg["timestamp"]),
    )


def devices_json(
    stamp_ns: int, devices: list[DeviceStatus], counters: dict[str, Any] | None = None
) -> dict[str, Any]:
    return {
        "timestamp": time_json(stamp_ns),
        "devices": [
            {"name": d.name, "connected": d.connected, "detail": d.detail} for d in devices
        ],
        "counters": counters or {},
    }
