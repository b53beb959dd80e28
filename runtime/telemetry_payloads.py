"""Telemetry payloads on the wire: encoders for what the robot publishes, validating parsers for
what it accepts, and decoders for subscribers. The schemas are documented in docs/telemetry.md;
every payload is UTF-8 JSON with a `schema` tag `sli.<topic>/<version>`.

Encoders run on the loop thread, so the per-tick one (`encode_state`) is plain dict building and
`json.dumps`; arrays (scan, maps) travel as base64 of little-endian binary, which numpy writes
and reads without per-element Python work.
"""

from __future__ import annotations

import base64
import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sli.drivers.base import Odometry, Scan, Tracks

SCHEMA_VERSION = 1
STATE_SCHEMA = f"sli.state/{SCHEMA_VERSION}"
SCAN_SCHEMA = f"sli.scan/{SCHEMA_VERSION}"
MAPS_SCHEMA = f"sli.maps/{SCHEMA_VERSION}"
STATS_SCHEMA = f"sli.stats/{SCHEMA_VERSION}"
EVENT_SCHEMA = f"sli.event/{SCHEMA_VERSION}"
STATUS_SCHEMA = f"sli.status/{SCHEMA_VERSION}"
TRACKS_SCHEMA = f"sli.tracks/{SCHEMA_VERSION}"

HEADER_KEYS = frozenset({"schema", "robot", "seq", "stamp_ns", "time"})

# Input limits: generous for real senders, small enough that a flood cannot cost the host much.
MAX_COMMAND_BYTES = 4096  # goal, estop
MAX_TRACKS_BYTES = 1 << 20
MAX_TRACKS = 256
MAX_COORDINATE = 1.0e4  # m from the odometry origin
MAX_PEDESTRIAN_SPEED = 10.0  # m/s
MAX_TRACK_AGE = 10.0  # s
MAX_REASON_CHARS = 200
# Checked before or while parsing, so that no input reaches Python's own limits (recursion,
# 4300-digit integers) or turns into an infinite float: the deepest valid input (tracks) nests
# 3 levels, and a double needs 17 significant digits.
MAX_NESTING = 8
MAX_NUMBER_CHARS = 40

SCAN_RANGE_ENCODING = "u16le_mm_b64"  # uint16 millimetres, 0 = no return
MAPS_CHANNELS = ("sensor", "ped_occupancy", "ped_vx", "ped_vy")
_MM_NO_RETURN = np.iinfo(np.uint16).max  # +inf: nothing within range
_MM_MAX = _MM_NO_RETURN - 1  # finite ranges saturate here


class PayloadError(ValueError):
    """An input payload was refused; the message says why in one line."""


Goal = tuple[float, float, float | None]


# One encoder for every message: json.dumps with options builds a new encoder per call.
_ENCODER = json.JSONEncoder(separators=(",", ":"), check_circular=False)


def _dumps(message: Mapping[str, Any]) -> bytes:
    return _ENCODER.encode(message).encode()


def _dumps_with_blob(message: Mapping[str, Any], key: str, blob: bytes) -> bytes:
    """`message` plus `key: base64(blob)` as the last field. Base64 needs no JSON escaping, so
    the (large) string is spliced in instead of being scanned character by character."""
    head = _ENCODER.encode(message).encode()
    return b'%s,"%s":"%s"}' % (head[:-1], key.encode(), base64.b64encode(blob))


def _num(value: float, digits: int) -> float | None:
    """JSON has no NaN: non-finite numbers travel as null."""
    return round(value, digits) if math.isfinite(value) else None


def encode_state(
    header: dict[str, Any],
    odom: Odometry | None,
    command: tuple[float, float],
    beep: bool,
    beep_prob: float | None,
    goal: Goal | None,
    safety: str,
    reasons: Sequence[str],
) -> bytes:
    if odom is None:
        pose = velocity = distance = None
    else:
        pose = {"x": _num(odom.x, 4), "y": _num(odom.y, 4), "yaw": _num(odom.yaw, 4)}
        velocity = {"v": _num(odom.v, 4), "omega": _num(odom.omega, 4)}
        distance = None if goal is None else _num(math.hypot(goal[0] - odom.x, goal[1] - odom.y), 4)
    header["odom_stamp_ns"] = None if odom is None else odom.stamp_ns
    header["pose"] = pose
    header["velocity"] = velocity
    header["command"] = {"v": _num(command[0], 4), "omega": _num(command[1], 4)}
    header["beep"] = bool(beep)
    header["beep_prob"] = None if beep_prob is None else _num(beep_prob, 4)
    header["goal"] = (
        None
        if goal is None
        else {
            "x": _num(goal[0], 4),
            "y": _num(goal[1], 4),
            "yaw": None if goal[2] is None else _num(goal[2], 4),
        }
    )
    header["distance_to_goal"] = distance
    header["safety"] = {"state": safety, "reasons": list(reasons)}
    return _dumps(header)


def tracks_fields(tracks: Tracks | None, legs: np.ndarray | None, source: str) -> dict[str, Any]:
    """The tracks the loop used (odometry frame) and, from the laser tracker, the legs of the
    newest scan (laser frame): the body of `sli.tracks/1` and of the `/sli/tracks` records."""
    people = []
    if tracks is not None:
        for i, (x, y), (vx, vy) in zip(
            tracks.ids.tolist(), tracks.positions.tolist(), tracks.velocities.tolist(), strict=True
        ):
            people.append(
                {"id": i, "x": _num(x, 3), "y": _num(y, 3), "vx": _num(vx, 3), "vy": _num(vy, 3)}
            )
    return {
        "source": source,
        "frame": "odom",
        "tracks_stamp_ns": None if tracks is None else tracks.stamp_ns,
        "tracks": people,
        "legs": [] if legs is None else [[_num(x, 3), _num(y, 3)] for x, y in legs.tolist()],
    }


class ScanEncoder:
    """Scan → `sli.scan/1`. A driver hands the same angles array with every scan, so the
    beam geometry is worked out once per array and reused, and the conversion to millimetres
    runs in buffers kept between calls (fresh temporaries cost more than the arithmetic)."""

    def __init__(self) -> None:
        self._angles: np.ndarray | None = None
        self._geometry: dict[str, Any] = {}
        self._metres = np.empty(0, np.float32)
        self._mm = np.empty(0, "<u2")

    def encode(self, header: dict[str, Any], scan: Scan) -> bytes:
        if scan.angles is not self._angles:
            self._geometry = scan_geometry(scan.angles)
            self._angles = scan.angles
        if self._mm.size != scan.ranges.size:
            self._metres = np.empty(scan.ranges.size, np.float32)
            self._mm = np.empty(scan.ranges.size, "<u2")
        mm = self._metres
        np.multiply(scan.ranges, 1000.0, out=mm, casting="unsafe")
        # Invalid (NaN, -inf, ≤ 0) becomes 0, no return (+inf) 65535; finite ranges saturate at
        # 65.534 m.
        np.nan_to_num(mm, copy=False, nan=0.0, posinf=float(_MM_NO_RETURN), neginf=0.0)
        np.clip(mm, 0.0, float(_MM_NO_RETURN), out=mm)
        np.rint(mm, out=mm)
        self._mm[...] = mm
        self._mm[(self._mm == _MM_NO_RETURN) & np.isfinite(scan.ranges)] = _MM_MAX
        header["stamp_ns"] = scan.stamp_ns
        header["range_min"] = _num(float(scan.range_min), 4)
        header["range_max"] = _num(float(scan.range_max), 4)
        header.update(self._geometry)
        header["encoding"] = SCAN_RANGE_ENCODING
        return _dumps_with_blob(header, "ranges", self._mm.tobytes())


def scan_geometry(angles: np.ndarray) -> dict[str, Any]:
    """Evenly spaced beams as (angle_min, angle_increment); anything else as float32 angles."""
    angles = np.asarray(angles, dtype=np.float64)
    count = int(angles.size)
    if count >= 2:
        increment = (angles[-1] - angles[0]) / (count - 1)
        expected = angles[0] + increment * np.arange(count)
        if np.all(np.abs(angles - expected) <= 1e-5):
            return {"count": count, "angle_min": float(angles[0]), "angle_increment": increment}
    return {
        "count": count,
        "angles": base64.b64encode(angles.astype("<f4").tobytes()).decode("ascii"),
    }


def decode_scan(message: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(ranges in m: NaN where invalid, +inf where nothing was in range; angles in rad) from a
    decoded `sli.scan/1` message."""
    mm = np.frombuffer(base64.b64decode(message["ranges"]), dtype="<u2")
    ranges = np.where(mm == 0, np.nan, mm / 1000.0)
    ranges[mm == _MM_NO_RETURN] = np.inf
    if "angles" in message:
        angles = np.frombuffer(base64.b64decode(message["angles"]), dtype="<f4").astype(float)
    else:
        angles = message["angle_min"] + message["angle_increment"] * np.arange(message["count"])
    return ranges, angles


class MapsEncoder:
    """Observation maps → `sli.maps/1`: the sensor map and the pedestrian channels stacked as
    float16 into a buffer kept between calls."""

    def __init__(self) -> None:
        self._stack = np.empty((0, 0, 0), "<f2")

    def encode(
        self, header: dict[str, Any], sensor_map: np.ndarray, ped_map: np.ndarray, resolution: float
    ) -> bytes:
        sensor = sensor_map.reshape(-1, *sensor_map.shape[-2:])
        peds = ped_map.reshape(-1, *ped_map.shape[-2:])
        shape = (sensor.shape[0] + peds.shape[0], *sensor.shape[1:])
        if self._stack.shape != shape:
            self._stack = np.empty(shape, "<f2")
        self._stack[: sensor.shape[0]] = sensor
        self._stack[sensor.shape[0] :] = peds
        header["channels"] = list(MAPS_CHANNELS[: shape[0]])
        header["resolution"] = resolution
        header["dtype"] = "<f2"
        header["shape"] = list(shape)
        return _dumps_with_blob(header, "data", self._stack.tobytes())


def decode_maps(message: Mapping[str, Any]) -> np.ndarray:
    """float32 [channels, rows, cols] from a decoded `sli.maps/1` message."""
    raw = np.frombuffer(base64.b64decode(message["data"]), dtype=message["dtype"])
    return raw.reshape(message["shape"]).astype(np.float32)


def plain_json(value: Any) -> Any:
    """A JSON-safe copy of what the loop hands over: numpy scalars and arrays become Python
    values, non-finite floats null. For the low-rate payloads (stats, status, events)."""
    if isinstance(value, Mapping):
        return {str(key): plain_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [plain_json(item) for item in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


def dumps_compact(message: Mapping[str, Any]) -> bytes:
    return _dumps(plain_json(message))


# ---- inputs -------------------------------------------------------------------------------


def _reject_constant(name: str) -> float:
    raise PayloadError(f"{name} is not a number JSON allows")


def _check_number_length(text: str) -> None:
    if len(text) > MAX_NUMBER_CHARS:
        raise PayloadError(f"a number of {len(text)} characters exceeds {MAX_NUMBER_CHARS}")


def _parse_int(text: str) -> int:
    _check_number_length(text)
    return int(text)


def _parse_float(text: str) -> float:
    _check_number_length(text)
    value = float(text)
    if not math.isfinite(value):
        raise PayloadError(f"{text} is not finite as a double")
    return value


# A JSON string: what lies inside one is not structure.
_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_OPENING = np.zeros(256, np.int8)
_OPENING[[ord("["), ord("{")]] = 1
_OPENING[[ord("]"), ord("}")]] = -1


def nesting_depth(payload: bytes) -> int:
    """How deep arrays and objects nest in `payload`, without parsing it (vectorised: a
    megabyte of brackets costs milliseconds, not Python's recursion limit)."""
    structure = np.frombuffer(_JSON_STRING.sub(b"", payload), np.uint8)
    if structure.size == 0:
        return 0
    return int(np.cumsum(_OPENING[structure], dtype=np.int64).max(initial=0))


def _load_object(payload: bytes, limit: int) -> dict[str, Any]:
    if len(payload) > limit:
        raise PayloadError(f"payload of {len(payload)} bytes exceeds {limit}")
    depth = nesting_depth(payload)
    if depth > MAX_NESTING:
        raise PayloadError(f"nesting depth {depth} exceeds {MAX_NESTING}")
    try:
        value = json.loads(
            payload,
            parse_constant=_reject_constant,
            parse_int=_parse_int,
            parse_float=_parse_float,
        )
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise PayloadError(f"not JSON: {err}") from None
    if not isinstance(value, dict):
        raise PayloadError("expected a JSON object")
    return value


def _check_keys(obj: Mapping[str, Any], required: set[str], optional: set[str], what: str) -> None:
    missing = required - obj.keys()
    if missing:
        raise PayloadError(f"{what}: missing {', '.join(sorted(missing))}")
    unknown = obj.keys() - required - optional
    if unknown:
        raise PayloadError(f"{what}: unknown field {', '.join(sorted(unknown))}")


def _finite(obj: Mapping[str, Any], key: str, limit: float, what: str) -> float:
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PayloadError(f"{what}: {key} must be a number")
    value = float(value)
    if not math.isfinite(value) or abs(value) > limit:
        raise PayloadError(f"{what}: {key} = {value!r} is not finite or beyond ±{limit:g}")
    return value


def _check_frame(obj: Mapping[str, Any], what: str) -> None:
    if obj.get("frame", "odom") != "odom":
        raise PayloadError(f'{what}: frame must be "odom", got {obj["frame"]!r}')


def parse_goal(payload: bytes) -> Goal:
    """`{"x": m, "y": m, "yaw": rad | null, "frame": "odom"}` (yaw and frame optional)."""
    obj = _load_object(payload, MAX_COMMAND_BYTES)
    _check_keys(obj, {"x", "y"}, {"yaw", "frame"}, "goal")
    _check_frame(obj, "goal")
    x = _finite(obj, "x", MAX_COORDINATE, "goal")
    y = _finite(obj, "y", MAX_COORDINATE, "goal")
    yaw = None if obj.get("yaw") is None else _finite(obj, "yaw", 100.0, "goal")
    return x, y, yaw


def parse_estop(payload: bytes) -> tuple[bool, str]:
    """`{"stop": true|false, "reason": "..."}` → (stop, reason); reason optional."""
    obj = _load_object(payload, MAX_COMMAND_BYTES)
    _check_keys(obj, {"stop"}, {"reason"}, "estop")
    if not isinstance(obj["stop"], bool):
        raise PayloadError("estop: stop must be true or false")
    reason = obj.get("reason", "")
    if not isinstance(reason, str):
        raise PayloadError("estop: reason must be a string")
    return obj["stop"], reason[:MAX_REASON_CHARS]


def parse_pedestrians(payload: bytes, arrival_ns: int) -> Tracks:
    """`{"tracks": [{"id", "x", "y", "vx", "vy"}, ...], "age_s": s, "frame": "odom"}` → Tracks
    stamped `arrival_ns - age_s` on the receiving host's clock (age_s and frame optional)."""
    obj = _load_object(payload, MAX_TRACKS_BYTES)
    _check_keys(obj, {"tracks"}, {"age_s", "frame"}, "pedestrians")
    _check_frame(obj, "pedestrians")
    age = 0.0 if "age_s" not in obj else _finite(obj, "age_s", MAX_TRACK_AGE, "pedestrians")
    if age < 0.0:
        raise PayloadError("pedestrians: age_s must not be negative")
    tracks = obj["tracks"]
    if not isinstance(tracks, list):
        raise PayloadError("pedestrians: tracks must be a list")
    if len(tracks) > MAX_TRACKS:
        raise PayloadError(f"pedestrians: {len(tracks)} tracks exceed {MAX_TRACKS}")
    ids = np.zeros(len(tracks), np.int64)
    positions = np.zeros((len(tracks), 2), np.float32)
    velocities = np.zeros((len(tracks), 2), np.float32)
    for i, track in enumerate(tracks):
        what = f"pedestrians: track {i}"
        if not isinstance(track, dict):
            raise PayloadError(f"{what} must be an object")
        _check_keys(track, {"id", "x", "y", "vx", "vy"}, set(), what)
        track_id = track["id"]
        if isinstance(track_id, bool) or not isinstance(track_id, int) or not 0 <= track_id < 2**63:
            raise PayloadError(f"{what}: id must be an integer in [0, 2^63)")
        ids[i] = track_id
        positions[i] = (
            _finite(track, "x", MAX_COORDINATE, what),
            _finite(track, "y", MAX_COORDINATE, what),
        )
        vx = _finite(track, "vx", MAX_PEDESTRIAN_SPEED, what)
        vy = _finite(track, "vy", MAX_PEDESTRIAN_SPEED, what)
        if math.hypot(vx, vy) > MAX_PEDESTRIAN_SPEED:
            raise PayloadError(f"{what}: speed above {MAX_PEDESTRIAN_SPEED:g} m/s")
        velocities[i] = (vx, vy)
    if len(set(ids.tolist())) != len(tracks):
        raise PayloadError("pedestrians: track ids must be unique")
    return Tracks(
        ids=ids, positions=positions, velocities=velocities, stamp_ns=arrival_ns - round(age * 1e9)
    )
