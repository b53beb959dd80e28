"""Kobuki serial protocol: frames and every feedback sub-payload and command, as typed records.

Frame = `AA 55 | LEN | payload | CS`; LEN counts payload bytes; CS is the XOR of LEN and the
payload. A payload is a run of sub-payloads `ID | subLEN | data`, all fields little-endian.
Feedback records decode from the base's stream; command records decode too (the emulator reads
them) and both sides encode (the driver sends commands, the emulator sends feedback).
"""

from __future__ import annotations

import functools
import math
import struct
from dataclasses import asdict, dataclass, fields
from enum import IntEnum, IntFlag
from typing import Any, ClassVar, Self

HEADER = b"\xaa\x55"
# A real feedback frame with every extra and 3 raw-gyro samples holds 124 payload bytes; a
# misread 0xAA header byte taken as LEN (170) must fail this check.
MIN_PAYLOAD = 2
MAX_PAYLOAD = 160

METRES_PER_TICK = 0.000085292090497737556558
GYRO_DPS_PER_DIGIT = 0.00875
SOUND_NOTE_SECONDS = 0.00000275


class MalformedPayload(ValueError):
    """A sub-payload chain that does not fit its frame, or a sub-payload of impossible size."""


def checksum(body: bytes | bytearray) -> int:
    """XOR of all bytes of `body` (LEN and payload): folds the integer in halves, which is
    several times faster in CPython than a byte loop."""
    n = len(body)
    x = int.from_bytes(body, "little")
    while n > 1:
        half = (n + 1) // 2
        x = (x & ((1 << (8 * half)) - 1)) ^ (x >> (8 * half))
        n = half
    return x


def encode_frame(payload: bytes) -> bytes:
    if not MIN_PAYLOAD <= len(payload) <= MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes cannot be framed")
    body = bytes((len(payload),)) + payload
    return HEADER + body + bytes((checksum(body),))


def chain_fits(payload: bytes | bytearray, start: int, end: int) -> bool:
    """True if the sub-payload headers between `start` and `end` end exactly at `end`."""
    i = start
    while i < end:
        if i + 2 > end:
            return False
        i += 2 + payload[i + 1]
    return i == end


@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


class SubPayload:
    """A fixed-size record `ID | size | struct`: subclasses are dataclasses whose fields follow
    `STRUCT` in order (tuple fields take as many struct items as they hold)."""

    __slots__ = ()
    ID: ClassVar[int]
    NAME: ClassVar[str]
    STRUCT: ClassVar[struct.Struct]

    @classmethod
    def from_bytes(cls, data: bytes) -> Self:
        if len(data) != cls.STRUCT.size:
            raise MalformedPayload(f"{cls.NAME}: {len(data)} bytes, expected {cls.STRUCT.size}")
        return cls(*cls.STRUCT.unpack(data))

    def data_bytes(self) -> bytes:
        return self.STRUCT.pack(*[getattr(self, name) for name in _field_names(type(self))])

    def to_bytes(self) -> bytes:
        data = self.data_bytes()
        return bytes((self.ID, len(data))) + data

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)  # type: ignore[call-overload]


@dataclass(frozen=True, slots=True)
class UnknownSubPayload:
    """A sub-payload with an ID this codec does not know, or one of impossible size."""

    id: int
    data: bytes

    def to_bytes(self) -> bytes:
        return bytes((self.id, len(self.data))) + self.data

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "data": self.data.hex()}


# ---------------------------------------------------------------------------------- feedback


@dataclass(frozen=True, slots=True)
class BasicSensor(SubPayload):
    ID: ClassVar[int] = 1
    NAME: ClassVar[str] = "basic_sensor"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<HBBBHHbbBBBB")
    timestamp_ms: int  # wraps at 65536
    bumper: int  # right 1, centre 2, left 4
    wheel_drop: int  # right 1, left 2
    cliff: int  # right 1, centre 2, left 4
    left_encoder: int
    right_encoder: int
    left_pwm: int
    right_pwm: int
    buttons: int  # B0 1, B1 2, B2 4
    charger: int  # low nibble 0 discharging, 2 charged, 6 charging; 0x10 adapter
    battery: int  # 0.1 V
    overcurrent: int  # left 1, right 2

    @property
    def battery_v(self) -> float:
        return self.battery / 10.0

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "battery_v": self.battery_v}


@dataclass(frozen=True, slots=True)
class DockingIR(SubPayload):
    ID: ClassVar[int] = 3
    NAME: ClassVar[str] = "docking_ir"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<BBB")
    right: int
    central: int
    left: int


@dataclass(frozen=True, slots=True)
class Inertial(SubPayload):
    ID: ClassVar[int] = 4
    NAME: ClassVar[str] = "inertial"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<hh3s")
    angle: int  # 0.01 degree
    angle_rate: int  # 0.01 degree/s
    unused: bytes = b"\0\0\0"

    @property
    def angle_rad(self) -> float:
        return math.radians(self.angle / 100.0)

    @property
    def angle_rate_rad_s(self) -> float:
        return math.radians(self.angle_rate / 100.0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "angle": self.angle,
            "angle_rate": self.angle_rate,
            "unused": self.unused.hex(),
            "angle_deg": self.angle / 100.0,
            "angle_rate_deg_s": self.angle_rate / 100.0,
            "angle_rad": self.angle_rad,
            "angle_rate_rad_s": self.angle_rate_rad_s,
        }


@dataclass(frozen=True, slots=True)
class CliffAdc(SubPayload):
    ID: ClassVar[int] = 5
    NAME: ClassVar[str] = "cliff_adc"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<HHH")
    right: int
    centre: int
    left: int


@dataclass(frozen=True, slots=True)
class Current(SubPayload):
    ID: ClassVar[int] = 6
    NAME: ClassVar[str] = "current"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<BB")
    left: int  # 10 mA
    right: int  # 10 mA

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "left_a": self.left / 100.0, "right_a": self.right / 100.0}


@dataclass(frozen=True, slots=True)
class _Version(SubPayload):
    """`u32 0x00MMmmpp`; the first firmwares sent a 2-byte decimal code instead (`legacy`)."""

    STRUCT: ClassVar[struct.Struct] = struct.Struct("<I")
    LEGACY: ClassVar[dict[int, int]]  # 2-byte code -> u32 version, as the reference driver maps
    version: int
    legacy: int | None = None  # the 2-byte code where the device sent one

    @property
    def major(self) -> int:
        return (self.version >> 16) & 0xFF

    @property
    def minor(self) -> int:
        return (self.version >> 8) & 0xFF

    @property
    def patch(self) -> int:
        return self.version & 0xFF

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}"

    @classmethod
    def from_bytes(cls, data: bytes) -> Self:
        if len(data) == 2:
            code = int.from_bytes(data, "little")
            return cls(cls.LEGACY.get(code, 0), code)
        return super(_Version, cls).from_bytes(data)

    def data_bytes(self) -> bytes:
        if self.legacy is not None:
            return self.legacy.to_bytes(2, "little")
        return self.STRUCT.pack(self.version)

    @classmethod
    def of(cls, major: int, minor: int, patch: int) -> Self:
        return cls((major << 16) | (minor << 8) | patch)

    def to_dict(self) -> dict[str, Any]:
        return {"version": self.version, "legacy": self.legacy, "text": str(self)}


@dataclass(frozen=True, slots=True)
class HardwareVersion(_Version):
    ID: ClassVar[int] = 10
    NAME: ClassVar[str] = "hardware_version"
    LEGACY: ClassVar[dict[int, int]] = {104: 0x010004}


@dataclass(frozen=True, slots=True)
class FirmwareVersion(_Version):
    ID: ClassVar[int] = 11
    NAME: ClassVar[str] = "firmware_version"
    LEGACY: ClassVar[dict[int, int]] = {
        123: 0x010000,
        110: 0x010100,
        10100: 0x010100,
        111: 0x010101,
        10101: 0x010101,
    }


@dataclass(frozen=True, slots=True)
class RawGyro(SubPayload):
    ID: ClassVar[int] = 13
    NAME: ClassVar[str] = "raw_gyro"
    frame_id: int
    samples: tuple[tuple[int, int, int], ...]  # (x, y, z) digits, 0.00875 deg/s each

    @classmethod
    def from_bytes(cls, data: bytes) -> Self:
        n, rest = divmod(len(data) - 2, 6)
        if len(data) < 2 or rest or data[1] != 3 * n:
            raise MalformedPayload(f"raw_gyro: {len(data)} bytes, word count {data[1:2].hex()}")
        words = struct.unpack_from(f"<{3 * n}h", data, 2)
        return cls(data[0], tuple(words[i : i + 3] for i in range(0, 3 * n, 3)))  # type: ignore[misc]

    def data_bytes(self) -> bytes:
        words = [w for sample in self.samples for w in sample]
        return bytes((self.frame_id, len(words))) + struct.pack(f"<{len(words)}h", *words)

    def rates_rad_s(self) -> list[tuple[float, float, float]]:
        k = math.radians(GYRO_DPS_PER_DIGIT)
        return [(x * k, y * k, z * k) for x, y, z in self.samples]

    def to_dict(self) -> dict[str, Any]:
        return {
            "frame_id": self.frame_id,
            "samples": [list(s) for s in self.samples],
            "rates_rad_s": [list(r) for r in self.rates_rad_s()],
        }


@dataclass(frozen=True, slots=True)
class GpInput(SubPayload):
    ID: ClassVar[int] = 16
    NAME: ClassVar[str] = "gp_input"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<H4H3H")
    digital: int
    analog: tuple[int, int, int, int]
    unused: tuple[int, int, int] = (0, 0, 0)

    @classmethod
    def from_bytes(cls, data: bytes) -> Self:
        if len(data) != cls.STRUCT.size:
            raise MalformedPayload(f"gp_input: {len(data)} bytes, expected {cls.STRUCT.size}")
        v = cls.STRUCT.unpack(data)
        return cls(v[0], v[1:5], v[5:8])  # type: ignore[arg-type]

    def data_bytes(self) -> bytes:
        return self.STRUCT.pack(self.digital, *self.analog, *self.unused)


@dataclass(frozen=True, slots=True)
class UniqueId(SubPayload):
    ID: ClassVar[int] = 19
    NAME: ClassVar[str] = "unique_id"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<III")
    udid0: int
    udid1: int
    udid2: int

    def __str__(self) -> str:
        return f"{self.udid0:08x}-{self.udid1:08x}-{self.udid2:08x}"

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "text": str(self)}


class GainType(IntEnum):
    FACTORY = 0
    USER = 1


@dataclass(frozen=True, slots=True)
class ControllerInfo(SubPayload):
    ID: ClassVar[int] = 21
    NAME: ClassVar[str] = "controller_info"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<BIII")
    type: int  # GainType
    p: int  # gain x 1000
    i: int
    d: int


FEEDBACK_TYPES: dict[int, type[SubPayload]] = {
    cls.ID: cls
    for cls in (
        BasicSensor,
        DockingIR,
        Inertial,
        CliffAdc,
        Current,
        HardwareVersion,
        FirmwareVersion,
        RawGyro,
        GpInput,
        UniqueId,
        ControllerInfo,
    )
}

# ---------------------------------------------------------------------------------- commands


@dataclass(frozen=True, slots=True)
class BaseControl(SubPayload):
    ID: ClassVar[int] = 1
    NAME: ClassVar[str] = "base_control"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<hh")
    speed: int  # mm/s
    radius: int  # mm, positive = arc centre on the left; 0 straight, 1 turn in place


@dataclass(frozen=True, slots=True)
class Sound(SubPayload):
    ID: ClassVar[int] = 3
    NAME: ClassVar[str] = "sound"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<HB")
    note: int  # 1 / (f * 2.75 us)
    duration_ms: int

    @classmethod
    def tone(cls, frequency_hz: float, duration_ms: int) -> Sound:
        return cls(min(0xFFFF, round(1.0 / (frequency_hz * SOUND_NOTE_SECONDS))), duration_ms)

    @property
    def frequency_hz(self) -> float:
        return 1.0 / (self.note * SOUND_NOTE_SECONDS) if self.note else 0.0


class Sequence(IntEnum):
    ON = 0
    OFF = 1
    RECHARGE = 2
    BUTTON = 3
    ERROR = 4
    CLEANING_START = 5
    CLEANING_END = 6


@dataclass(frozen=True, slots=True)
class SoundSequence(SubPayload):
    ID: ClassVar[int] = 4
    NAME: ClassVar[str] = "sound_sequence"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<B")
    sequence: int  # Sequence


class Extra(IntFlag):
    HARDWARE_VERSION = 1
    FIRMWARE_VERSION = 2
    UNIQUE_ID = 8


@dataclass(frozen=True, slots=True)
class RequestExtra(SubPayload):
    ID: ClassVar[int] = 9
    NAME: ClassVar[str] = "request_extra"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<H")
    flags: int  # Extra


@dataclass(frozen=True, slots=True)
class GpOutput(SubPayload):
    ID: ClassVar[int] = 12
    NAME: ClassVar[str] = "gp_output"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<H")
    bits: int  # digital out 0x000F, power rails 0x00F0, LEDs 0x0F00; sets all at once


@dataclass(frozen=True, slots=True)
class SetControllerGain(SubPayload):
    ID: ClassVar[int] = 13
    NAME: ClassVar[str] = "set_controller_gain"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<BIII")
    type: int  # GainType
    p: int  # gain x 1000
    i: int
    d: int


@dataclass(frozen=True, slots=True)
class GetControllerGain(SubPayload):
    ID: ClassVar[int] = 14
    NAME: ClassVar[str] = "get_controller_gain"
    STRUCT: ClassVar[struct.Struct] = struct.Struct("<B")
    reserved: int = 0


COMMAND_TYPES: dict[int, type[SubPayload]] = {
    cls.ID: cls
    for cls in (
        BaseControl,
        Sound,
        SoundSequence,
        RequestExtra,
        GpOutput,
        SetControllerGain,
        GetControllerGain,
    )
}


def encode_records(*records: SubPayload | UnknownSubPayload) -> bytes:
    """One frame holding `records` in order (commands, or feedback for the emulator)."""
    return encode_frame(b"".join(r.to_bytes() for r in records))


def split_payload(
    payload: bytes, types: dict[int, type[SubPayload]]
) -> tuple[list[SubPayload], list[UnknownSubPayload], list[UnknownSubPayload]]:
    """Decode a payload into (known records, unknown IDs, known IDs of impossible size)."""
    known: list[SubPayload] = []
    unknown: list[UnknownSubPayload] = []
    malformed: list[UnknownSubPayload] = []
    i, n = 0, len(payload)
    while i < n:
        if i + 2 > n or i + 2 + payload[i + 1] > n:
            raise MalformedPayload(f"sub-payload at byte {i} runs past the end of the payload")
        sid, j = payload[i], i + 2 + payload[i + 1]
        data = payload[i + 2 : j]
        cls = types.get(sid)
        if cls is None:
            unknown.append(UnknownSubPayload(sid, data))
        else:
            try:
                known.append(cls.from_bytes(data))
            except MalformedPayload:
                malformed.append(UnknownSubPayload(sid, data))
        i = j
    return known, unknown, malformed


@dataclass(frozen=True, slots=True)
class Feedback:
    """One decoded feedback frame, host-stamped (`time.monotonic_ns()`) when its bytes arrived;
    the session restamps it at the base's time (`sli.drivers.kobuki.clock`)."""

    stamp_ns: int = 0
    basic_sensor: BasicSensor | None = None
    docking_ir: DockingIR | None = None
    inertial: Inertial | None = None
    cliff_adc: CliffAdc | None = None
    current: Current | None = None
    hardware_version: HardwareVersion | None = None
    firmware_version: FirmwareVersion | None = None
    raw_gyro: RawGyro | None = None
    gp_input: GpInput | None = None
    unique_id: UniqueId | None = None
    controller_info: ControllerInfo | None = None
    unknown: tuple[UnknownSubPayload, ...] = ()
    malformed: tuple[UnknownSubPayload, ...] = ()

    @classmethod
    def decode(cls, payload: bytes, stamp_ns: int = 0) -> Feedback:
        known, unknown, malformed = split_payload(payload, FEEDBACK_TYPES)
        return cls(
            stamp_ns,
            **{r.NAME: r for r in known},  # type: ignore[arg-type]
            unknown=tuple(unknown),
            malformed=tuple(malformed),
        )

    def records(self) -> list[SubPayload]:
        return [r for r in (getattr(self, cls.NAME) for cls in FEEDBACK_TYPES.values()) if r]

    def encode(self) -> bytes:
        return encode_records(*self.records(), *self.unknown, *self.malformed)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"stamp_ns": self.stamp_ns}
        out.update((r.NAME, r.to_dict()) for r in self.records())
        if self.unknown:
            out["unknown"] = [u.to_dict() for u in self.unknown]
        if self.malformed:
            out["malformed"] = [u.to_dict() for u in self.malformed]
        return out


@dataclass(frozen=True, slots=True)
class CommandFrame:
    """One decoded command frame (what the emulator receives)."""

    commands: tuple[SubPayload, ...]
    unknown: tuple[UnknownSubPayload, ...] = ()
    malformed: tuple[UnknownSubPayload, ...] = ()
    stamp_ns: int = 0

    @classmethod
    def decode(cls, payload: bytes, stamp_ns: int = 0) -> CommandFrame:
        known, unknown, malformed = split_payload(payload, COMMAND_TYPES)
        return cls(tuple(known), tuple(unknown), tuple(malformed), stamp_ns)
