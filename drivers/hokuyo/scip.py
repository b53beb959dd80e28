"""SCIP 2.0 codec: character encodings, line checksums, status meanings, command strings.

Pure functions over bytes, no I/O. The streaming reply parser (`parser.py`) and the emulator
both build on these, so one implementation defines the wire format on both sides.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

LF = b"\n"
CHARS_PER_LINE = 64  # data characters per line before the checksum
ENCODING_OFFSET = 0x30  # each character carries (char - 0x30) as 6 bits
TIMESTAMP_CHARS = 4
TIMESTAMP_MODULUS = 1 << 24  # the sensor's millisecond counter is 24 bits wide


class ScipError(ValueError):
    """Bytes that do not follow SCIP 2.0; the message says what is wrong, in one line."""


# --- character encoding -------------------------------------------------------------------


def checksum(payload: bytes) -> int:
    """The checksum character of a line: sum of its bytes, low 6 bits, plus 0x30."""
    return (sum(payload) & 0x3F) + ENCODING_OFFSET


def decode_value(chars: bytes) -> int:
    """Decode one 2-, 3- or 4-character value (6 bits per character, most significant first)."""
    value = 0
    for c in chars:
        digit = c - ENCODING_OFFSET
        if not 0 <= digit < 64:
            raise ScipError(f"character {c!r} outside the SCIP encoding range 0x30..0x6F")
        value = (value << 6) | digit
    return value


def encode_value(value: int, width: int) -> bytes:
    """Encode a non-negative integer in `width` characters."""
    if not 0 <= value < 1 << (6 * width):
        raise ScipError(f"value {value} does not fit in {width} SCIP characters")
    return bytes(((value >> (6 * (width - 1 - i))) & 0x3F) + ENCODING_OFFSET for i in range(width))


_WEIGHTS = {w: (1 << (6 * np.arange(w - 1, -1, -1))).astype(np.int32) for w in (2, 3, 4)}


def decode_values(data: bytes, width: int) -> np.ndarray:
    """Decode a joined data block (checksums already stripped) into int32 values, vectorised."""
    if width not in _WEIGHTS:
        raise ScipError(f"unsupported value width {width}")
    if len(data) % width:
        raise ScipError(f"data block of {len(data)} characters is not a multiple of {width}")
    digits = np.frombuffer(data, np.uint8).reshape(-1, width).astype(np.int32) - ENCODING_OFFSET
    if digits.size and (digits.min() < 0 or digits.max() > 63):
        raise ScipError("data block holds characters outside the SCIP encoding range")
    if width == 3:  # the common case (GD/MD), written out: faster than a matrix product
        return (digits[:, 0] << 12) | (digits[:, 1] << 6) | digits[:, 2]
    return digits @ _WEIGHTS[width]


def encode_values(values: np.ndarray, width: int) -> bytes:
    """Encode an array of non-negative integers (each < 64**width) as one joined data block."""
    v = np.asarray(values, dtype=np.int64)
    if v.size and (v.min() < 0 or v.max() >= 1 << (6 * width)):
        raise ScipError(f"values do not fit in {width} SCIP characters")
    shifts = 6 * np.arange(width - 1, -1, -1)
    digits = ((v[:, None] >> shifts) & 0x3F) + ENCODING_OFFSET
    return digits.astype(np.uint8).tobytes()


# --- lines ----------------------------------------------------------------------------------


def with_checksum(payload: bytes) -> bytes:
    """A data or status line: the payload followed by its checksum character."""
    return payload + bytes((checksum(payload),))


def parameter_line(key: str, value: str) -> bytes:
    """A `KEY:value;C` line of a VV/PP/II reply: the `;` is not part of the checksum."""
    payload = f"{key}:{value}".encode("ascii")
    return payload + b";" + bytes((checksum(payload),))


def line_checksum_ok(line: bytes) -> bool:
    """A data or status line (without its line end) whose last byte is a valid checksum."""
    return len(line) >= 2 and line[-1] == checksum(line[:-1])


def parse_parameter_line(line: bytes) -> tuple[str, str] | None:
    """`KEY:value;C` → (key, value) when the checksum holds, else None."""
    if len(line) < 4 or line[-2:-1] != b";" or line[-1] != checksum(line[:-2]):
        return None
    key, sep, value = line[:-2].partition(b":")
    if not sep or not key:
        return None
    return key.decode("ascii", "replace"), value.decode("ascii", "replace")


def split_block(data: bytes) -> list[bytes]:
    """Split a joined data block into lines of at most 64 characters, each with its checksum."""
    return [
        with_checksum(data[i : i + CHARS_PER_LINE]) for i in range(0, len(data), CHARS_PER_LINE)
    ]


def join_block(lines: list[bytes]) -> bytes | None:
    """Check each line's checksum and join the payloads of a data block; None on a bad checksum.

    Lines end in their checksum character; all but the last hold exactly 64 characters (the
    caller's layout rules guarantee it). Vectorised: one numpy pass over the full lines.
    """
    if not lines:
        return b""
    last = lines[-1]
    if not line_checksum_ok(last):
        return None
    full = lines[:-1]
    if not full:
        return last[:-1]
    arr = np.frombuffer(b"".join(full), np.uint8).reshape(len(full), CHARS_PER_LINE + 1)
    payload = arr[:, :CHARS_PER_LINE]
    sums = (payload.sum(axis=1, dtype=np.int64) & 0x3F) + ENCODING_OFFSET
    if not np.array_equal(sums, arr[:, CHARS_PER_LINE]):
        return None
    return payload.tobytes() + last[:-1]


def encode_reply(echo: bytes, status: str, data_lines: list[bytes] | None = None) -> bytes:
    """A whole reply as a sensor sends it: echo, status (two characters get a checksum; a
    one-character SCIP 1.1 status does not), data lines (with their checksums), empty line."""
    status_line = with_checksum(status.encode("ascii")) if len(status) == 2 else status.encode()
    lines = [echo, status_line, *(data_lines or [])]
    return LF.join(lines) + LF + LF


def scan_data_lines(timestamp_ms: int, values: np.ndarray, width: int) -> list[bytes]:
    """Timestamp line and data block lines of a GD/MD reply."""
    stamp = with_checksum(encode_value(timestamp_ms % TIMESTAMP_MODULUS, TIMESTAMP_CHARS))
    return [stamp, *split_block(encode_values(values, width))]


# --- commands -------------------------------------------------------------------------------

SCAN_COMMANDS = {"GD": 3, "GS": 2, "MD": 3, "MS": 2}  # code -> characters per value
PARAMETER_COMMANDS = frozenset({"VV", "PP", "II"})
MAX_TAG_CHARS = 16

# One echo line: a SCIP 2.0 command as the host sent it (MD echoes carry the remaining scan
# count in place of the requested one), optionally followed by `;tag`.
ECHO_PATTERN = re.compile(
    rb"(?:SCIP2\.0|VV|PP|II|BM|QT|RS|RT|TM[0-2]|G[DS]\d{10}|M[DS]\d{13}|SS\d{6}|CR\d{2}|HS\d)"
    rb"(?:;[\x21-\x7e]{1,%d})?" % MAX_TAG_CHARS
)


def command_code(echo: bytes) -> str:
    """`SCIP2.0`, `TM0`..`TM2` or the two-letter code of an echo line the pattern accepted."""
    body = echo.split(b";", 1)[0]
    if body.startswith((b"SCIP", b"TM")):
        return body.decode("ascii")
    return body[:2].decode("ascii")


@dataclass(frozen=True, slots=True)
class ScanRequest:
    """The parameters of a GD/GS/MD/MS command (or of its echo)."""

    code: str
    start: int
    end: int
    cluster: int
    interval: int = 0
    count: int = 0  # requested scans (0 = endless); in an MD scan echo: scans remaining

    @property
    def width(self) -> int:
        return SCAN_COMMANDS[self.code]

    @property
    def n_values(self) -> int:
        c = max(self.cluster, 1)
        return max(-(-(self.end - self.start + 1) // c), 0)

    @classmethod
    def from_echo(cls, echo: bytes) -> ScanRequest:
        body = echo.split(b";", 1)[0].decode("ascii", "replace")
        code = body[:2]
        if code not in SCAN_COMMANDS or not body[2:].isdigit():
            raise ScipError(f"{body!r} is not a scan command")
        digits = body[2:]
        expected = 10 if code[0] == "G" else 13
        if len(digits) != expected:
            raise ScipError(f"{body!r} has {len(digits)} parameter digits, expected {expected}")
        request = cls(code, int(digits[0:4]), int(digits[4:8]), int(digits[8:10]))
        if code[0] == "M":
            request = cls(
                code,
                request.start,
                request.end,
                request.cluster,
                int(digits[10]),
                int(digits[11:13]),
            )
        return request

    def command(self) -> bytes:
        """The command line (without line end) that asks for this scan."""
        if not (0 <= self.start <= self.end <= 9999 and 0 <= self.cluster <= 99):
            raise ScipError(f"invalid scan range {self.start}..{self.end} cluster {self.cluster}")
        head = f"{self.code}{self.start:04d}{self.end:04d}{self.cluster:02d}"
        if self.code[0] == "G":
            return head.encode("ascii")
        if not (0 <= self.interval <= 9 and 0 <= self.count <= 99):
            raise ScipError(f"invalid scan interval {self.interval} or count {self.count}")
        return f"{head}{self.interval:01d}{self.count:02d}".encode("ascii")


# --- statuses -------------------------------------------------------------------------------

_COMMON_STATUS = {
    "00": "ok",
    "0A": "unable to create transmission data or reply internally",
    "0B": "buffer shortage or command repeated that is already processed",
    "0C": "command with insufficient parameters (1)",
    "0D": "undefined command (1)",
    "0E": "undefined command (2)",
    "0F": "command with insufficient parameters (2)",
    "0G": "string characters in command exceed 16 letters",
    "0H": "string characters have invalid letters",
    "0I": "sensor is in firmware update mode",
}
_SCAN_STATUS = {
    "01": "starting step has a non-numeric value",
    "02": "end step has a non-numeric value",
    "03": "cluster count has a non-numeric value",
    "04": "end step is out of range",
    "05": "end step is smaller than starting step",
    "06": "scan interval has a non-numeric value",
    "07": "number of scans has a non-numeric value",
    "10": "laser is off",
    "98": "resumed after confirming normal laser operation",
    "99": "scan data follows",
}
_COMMAND_STATUS = {
    "BM": {"01": "unable to control due to laser malfunction", "02": "laser is already on"},
    "TM": {
        "01": "invalid control code",
        "02": "adjust mode on requested while already on",
        "03": "adjust mode off requested while already off",
        "04": "adjust mode is off when time was requested",
    },
    "SCIP2.0": {"0E": "already in SCIP 2.0"},
}


def status_meaning(command: str, status: str) -> str:
    """What a reply status means for the command that was echoed (`command` = its code)."""
    if status == "E" or (len(status) == 1 and status != "0"):
        return "SCIP 1.1 error reply (sensor is not in SCIP 2.0)"
    if status == "0":
        return "ok (SCIP 1.1 reply)"
    specific = _COMMAND_STATUS.get(command, {})
    if status in specific:
        return specific[status]
    if command in SCAN_COMMANDS:
        if status in _SCAN_STATUS:
            return _SCAN_STATUS[status]
        if status.isdigit() and 21 <= int(status) <= 49:
            return "processing stopped to verify an error"
        if status.isdigit() and 50 <= int(status) <= 97:
            return "hardware trouble (laser or motor malfunction)"
    return _COMMON_STATUS.get(status, "unknown status")
