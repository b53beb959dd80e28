"""Streaming SCIP 2.0 reply parser: bytes in any chunking → complete, verified replies.

A reply is an echo line, a status line, data lines and an empty line. The parser accepts CR,
LF or CR LF line ends, verifies every checksum and the exact data layout the echo implies
(a GD/MD echo fixes the number of data characters; one that names no step, its end before its
start, is malformed), and never raises on bad bytes. When a reply breaks (bad checksum, wrong
layout, cut short by a new reply) it is dropped, counted, and the lines after its echo are
searched again for the start of the next reply, so an intact reply is recovered whatever
garbage came before it.
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass

import numpy as np

from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.scip import (
    CHARS_PER_LINE,
    ECHO_PATTERN,
    ENCODING_OFFSET,
    PARAMETER_COMMANDS,
    SCAN_COMMANDS,
    ScanRequest,
    ScipError,
    command_code,
    decode_value,
    decode_values,
    join_block,
    line_checksum_ok,
    parse_parameter_line,
)

MAX_LINE = 96  # the longest valid line is 65 bytes (64 data + checksum); echoes are shorter
KEEP_TAIL = 40  # of an overlong line only the tail can still hold an echo (≤ 32 bytes)
ERROR_KINDS = ("checksum", "malformed", "truncated", "unexpected")

# Earliest position in a line from which the rest of the line is one echo: garbage that ran
# into an echo without a line end is skipped.
_ECHO_SUFFIX = re.compile(ECHO_PATTERN.pattern + rb"\Z")
_FULL_LINE = CHARS_PER_LINE + 1


@dataclass(frozen=True, slots=True)
class Reply:
    """One complete reply. `status` is two characters ("00", "99", …) or one for SCIP 1.1."""

    echo: bytes
    command: str  # "MD", "VV", "TM1", "SCIP2.0", …
    status: str
    data: bytes = b""  # scan data block, checksums stripped, lines joined
    timestamp: int | None = None  # sensor time in ms (24 bits) of a scan or a TM1 reply
    parameters: dict[str, str] | None = None  # KEY:value lines of VV/PP/II
    scan: ScanRequest | None = None  # parameters of a GD/GS/MD/MS echo

    def values(self) -> np.ndarray:
        """Raw int32 values of a scan reply (distances in mm, or error codes below DMIN)."""
        if self.scan is None:
            raise ScipError(f"{self.command} reply carries no scan data")
        return decode_values(self.data, self.scan.width)


def _layout(command: str, status: str) -> str:
    """What follows the status line: nothing, a time line, parameter lines or a scan."""
    if status == "00" and command in PARAMETER_COMMANDS:
        return "params"
    if status == "00" and command == "TM1":
        return "time"
    if command in SCAN_COMMANDS and status == ("00" if command[0] == "G" else "99"):
        return "scan"
    return "none"


def _chars_valid(data: bytes) -> bool:
    arr = np.frombuffer(data, np.uint8)
    return bool(((arr - np.uint8(ENCODING_OFFSET)) < 64).all())


class ReplyParser:
    """feed(bytes) → list of complete replies. Error counts accumulate in `errors`."""

    def __init__(self) -> None:
        self.errors: dict[str, int] = dict.fromkeys(ERROR_KINDS, 0)
        self.replies = 0
        self.garbage_bytes = 0
        self._partial = b""
        self._partial_overlong = False
        self._skip_lf = False
        self._pending: deque[tuple[bytes, bool, bool]] = deque()
        self._clear()

    def reset(self) -> None:
        """Forget any half-received line or reply (after draining the port)."""
        self._partial = b""
        self._partial_overlong = False
        self._skip_lf = False
        self._clear()

    @property
    def mid_reply(self) -> bool:
        """True while a reply (or a line) has started but not ended: at the end of a capture
        that reply was cut off."""
        return bool(self._lines or self._partial)

    def error_total(self) -> int:
        return self.errors["checksum"] + self.errors["malformed"] + self.errors["truncated"]

    def feed(self, data: bytes) -> list[Reply]:
        out: list[Reply] = []
        if not data:
            return out
        if self._skip_lf:
            self._skip_lf = False
            if data[:1] == b"\n":  # second half of a CR LF split across reads
                data = data[1:]
        buf = self._partial + data if self._partial else data
        end = max(buf.rfind(b"\n"), buf.rfind(b"\r"))
        if end < 0:
            self._keep_partial(buf)
            return out
        first_overlong = self._partial_overlong
        complete, rest = buf[: end + 1], buf[end + 1 :]
        self._skip_lf = not rest and complete.endswith(b"\r")
        self._partial, self._partial_overlong = b"", False
        self._keep_partial(rest)
        for i, line in enumerate(complete.splitlines()):
            overlong = first_overlong and i == 0
            if len(line) > MAX_LINE:
                self.garbage_bytes += len(line) - KEEP_TAIL
                line, overlong = line[-KEEP_TAIL:], True
            self._line(line, overlong, False, out)
            while self._pending:  # lines handed back by a rejected reply
                self._line(*self._pending.popleft(), out)
        return out

    # --- internals ------------------------------------------------------------------------

    def _keep_partial(self, rest: bytes) -> None:
        if len(rest) > MAX_LINE:
            self.garbage_bytes += len(rest) - KEEP_TAIL
            rest, self._partial_overlong = rest[-KEEP_TAIL:], True
        self._partial = rest

    def _clear(self) -> None:
        self._lines: list[bytes] = []
        self._status: str | None = None
        self._kind = "none"
        self._scan: ScanRequest | None = None
        self._expected = 0  # data characters the scan echo implies
        self._chars = 0
        self._short_seen = False

    def _line(self, line: bytes, overlong: bool, replayed: bool, out: list[Reply]) -> None:
        if not self._lines:
            self._idle_line(line, replayed)
        elif overlong:
            self._reject(line, "malformed")
        elif self._status is None:
            self._status_line(line)
        elif not line:
            self._finish(out)
        else:
            self._data_line(line)

    def _idle_line(self, line: bytes, replayed: bool) -> None:
        if not line:
            return
        match = _ECHO_SUFFIX.search(line)
        if match is None:
            if not replayed:
                self.errors["unexpected"] += 1
                self.garbage_bytes += len(line)
            return
        if not replayed:
            self.garbage_bytes += match.start()
        self._lines = [match.group()]

    def _status_line(self, line: bytes) -> None:
        if len(line) == 3 and line[:2].isalnum() and line_checksum_ok(line):
            status = line[:2].decode("ascii")
        elif len(line) == 1 and line.isalnum():  # SCIP 1.1 answers with one character
            status = line.decode("ascii")
        else:
            self._reject(line, "checksum" if len(line) == 3 else "malformed")
            return
        command = command_code(self._lines[0])
        self._kind = _layout(command, status)
        if self._kind == "scan":
            self._scan = ScanRequest.from_echo(self._lines[0])
            self._expected = self._scan.n_values * self._scan.width
        self._status = status
        self._lines.append(line)

    def _data_line(self, line: bytes) -> None:
        kind = self._kind
        n_data = len(self._lines) - 2  # data lines before this one
        if kind == "scan" and n_data > 0:
            # Lines are checksummed in one vectorised pass at the end; here only the layout.
            if len(line) < 2 or len(line) > _FULL_LINE or self._short_seen:
                self._reject(line, "malformed")
                return
            self._short_seen = len(line) < _FULL_LINE
            self._chars += len(line) - 1
            if self._chars > self._expected:
                self._reject(line, "malformed")
                return
        elif kind in ("scan", "time"):  # the timestamp line
            if n_data > 0 or len(line) != 5:
                self._reject(line, "malformed")
                return
            if not line_checksum_ok(line):
                self._reject(line, "checksum")
                return
        elif kind == "params":
            if parse_parameter_line(line) is None:
                shaped = b":" in line and line[-2:-1] == b";"
                self._reject(line, "checksum" if shaped else "malformed")
                return
        else:
            self._reject(line, "malformed")
            return
        self._lines.append(line)

    def _finish(self, out: list[Reply]) -> None:
        echo, status = self._lines[0], self._status
        assert status is not None
        command = command_code(echo)
        data_lines = self._lines[2:]
        kind = self._kind
        reply: Reply
        if kind == "none":
            reply = Reply(echo, command, status)
        elif kind == "params":
            pairs = (parse_parameter_line(line) for line in data_lines)
            reply = Reply(echo, command, status, parameters=dict(p for p in pairs if p))
        else:
            if not data_lines:
                self._reject(b"", "malformed")
                return
            try:
                timestamp = decode_value(data_lines[0][:-1])
            except ScipError:
                self._reject(b"", "malformed")
                return
            if kind == "time":
                reply = Reply(echo, command, status, timestamp=timestamp)
            else:
                scan = self._scan
                assert scan is not None
                if scan.n_values == 0 or self._chars != self._expected:  # 0: end before start
                    self._reject(b"", "malformed")
                    return
                data = join_block(data_lines[1:])
                if data is None:
                    self._reject(b"", "checksum")
                    return
                if not _chars_valid(data):
                    self._reject(b"", "malformed")
                    return
                reply = Reply(echo, command, status, data=data, timestamp=timestamp, scan=scan)
        self.replies += 1
        out.append(reply)
        self._clear()

    def _reject(self, line: bytes, kind: str) -> None:
        """Drop the reply in progress and search its lines (after the echo) for a new echo."""
        tail = [*self._lines[1:], line]
        if any(_ECHO_SUFFIX.search(t) for t in tail):
            kind = "truncated"
        self.errors[kind] += 1
        self._clear()
        self._pending.extendleft((t, False, True) for t in reversed(tail))


def decode_scan_reply(raw: bytes, geometry: ScanGeometry) -> tuple[int, np.ndarray]:
    """Decode one complete scan reply from raw bytes: (sensor ms, float32 ranges in m, +inf =
    no object within range, NaN = invalid; `ScanGeometry.ranges_m`). The whole receive path
    (line split, checksums, layout, decode) in one call, as the benchmarks time it; raises
    ScipError if `raw` holds no intact scan."""
    parser = ReplyParser()
    for reply in parser.feed(raw):
        if reply.scan is not None and reply.timestamp is not None:
            return reply.timestamp, geometry.ranges_m(reply.values())
    raise ScipError("no intact scan reply in the given bytes")
