"""Streaming Kobuki frame parser: finds frames in any byte stream and never raises on bad bytes.

A candidate frame is accepted when its LEN is plausible, its checksum matches and its
sub-payload chain ends exactly at LEN. A rejected candidate costs only its two header bytes:
the search resumes right after them, so a misread header cannot swallow good frames. One more
rule keeps a truncated frame from eating the next one: a candidate that would be accepted but
holds the header of another valid frame inside it is taken for a cut-short frame whose checksum
matched by chance (1 in 256), and the inner frame wins. (A real payload that happens to hold a
whole valid frame is far rarer than that.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Generic, Protocol, TypeVar

from sli.drivers.kobuki.codec import (
    HEADER,
    MAX_PAYLOAD,
    MIN_PAYLOAD,
    CommandFrame,
    Feedback,
    MalformedPayload,
    chain_fits,
    checksum,
)


class _Decoded(Protocol):
    @property
    def malformed(self) -> tuple[object, ...]: ...


T = TypeVar("T", bound=_Decoded)


@dataclass
class ParserCounters:
    """Error counts since the parser was made. `garbage_bytes` counts every byte that ended up
    in no accepted frame (rejected candidates included), so accepted frame bytes + garbage +
    buffered = bytes fed."""

    garbage_bytes: int = 0
    bad_checksum: int = 0
    bad_length: int = 0  # LEN outside [MIN_PAYLOAD, MAX_PAYLOAD]
    malformed: int = 0  # sub-payload chain not fitting LEN, or a known record of impossible size
    truncated: int = 0  # cut short by the next frame's header, or by the end of the input

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def total_errors(self) -> int:
        return self.bad_checksum + self.bad_length + self.malformed + self.truncated


# verdicts on a candidate frame
_ACCEPT, _WAIT, _BAD_LENGTH, _BAD_CHECKSUM, _MALFORMED, _TRUNCATED = range(6)


class FrameParser(Generic[T]):
    """Turns a byte stream into decoded frames. `decode(payload, stamp_ns)` builds one frame and
    may raise MalformedPayload; `max_payload` bounds the LEN byte."""

    def __init__(
        self, decode: Callable[[bytes, int], T], *, max_payload: int = MAX_PAYLOAD
    ) -> None:
        self._decode = decode
        self._max = max_payload
        self._buf = bytearray()
        self.counters = ParserCounters()
        self.frames = 0
        self.frame_bytes = 0

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def feed(self, data: bytes, stamp_ns: int = 0) -> list[T]:
        """Frames completed by `data`; bytes of a frame still arriving stay buffered."""
        self._buf += data
        return self._scan(stamp_ns, final=False)

    def finish(self, stamp_ns: int = 0) -> list[T]:
        """End of input: decide every buffered byte (a frame left incomplete counts as
        truncated) and leave the parser empty."""
        return self._scan(stamp_ns, final=True)

    def _candidate(self, buf: bytearray, p: int, final: bool) -> int:
        """Verdict on the frame whose header is at `p`."""
        n = len(buf)
        if p + 3 > n:
            return _TRUNCATED if final else _WAIT
        length = buf[p + 2]
        if not MIN_PAYLOAD <= length <= self._max:
            return _BAD_LENGTH
        end = p + 4 + length
        if end > n:
            return _TRUNCATED if final else _WAIT
        if checksum(buf[p + 2 : end]):
            return _BAD_CHECKSUM
        if not chain_fits(buf, p + 3, end - 1):
            return _MALFORMED
        return _ACCEPT

    def _scan(self, stamp_ns: int, final: bool) -> list[T]:
        buf, c, out = self._buf, self.counters, []
        n, pos = len(buf), 0
        while pos < n:
            p = buf.find(HEADER, pos)
            if p < 0:
                # a trailing 0xAA may be the first half of the next header
                keep = n - 1 if not final and buf[n - 1] == 0xAA else n
                c.garbage_bytes += keep - pos
                pos = keep
                break
            c.garbage_bytes += p - pos
            pos = p
            verdict = self._candidate(buf, p, final)
            if verdict == _WAIT:
                break
            if verdict != _ACCEPT:
                self._count_rejection(verdict)
                c.garbage_bytes += 2
                pos = p + 2
                continue
            end = p + 4 + buf[p + 2]
            inner = self._superseding_frame(buf, p, end, final)
            if inner == -1:
                break  # an inner candidate is still arriving
            if inner:
                c.truncated += 1
                c.garbage_bytes += inner - p
                pos = inner
                continue
            try:
                frame = self._decode(bytes(buf[p + 3 : end - 1]), stamp_ns)
            except MalformedPayload:  # the chain was checked; a decoder may be stricter
                c.malformed += 1
                c.garbage_bytes += 2
                pos = p + 2
                continue
            c.malformed += len(frame.malformed)
            self.frames += 1
            self.frame_bytes += end - p
            out.append(frame)
            pos = end
        del buf[:pos]
        return out

    def _count_rejection(self, verdict: int) -> None:
        c = self.counters
        if verdict == _BAD_LENGTH:
            c.bad_length += 1
        elif verdict == _BAD_CHECKSUM:
            c.bad_checksum += 1
        elif verdict == _MALFORMED:
            c.malformed += 1
        else:
            c.truncated += 1

    def _superseding_frame(self, buf: bytearray, p: int, end: int, final: bool) -> int:
        """Start of a valid frame whose header lies inside the frame [p, end); 0 if none, -1 if
        such a candidate needs more bytes to decide."""
        if not final and end == len(buf) and buf[end - 1] == 0xAA:
            return -1  # the checksum byte may start a header: wait for the byte after it
        q = buf.find(HEADER, p + 2, end + 1)
        while q >= 0:
            verdict = self._candidate(buf, q, final)
            if verdict == _ACCEPT:
                return q
            if verdict == _WAIT:
                return -1
            q = buf.find(HEADER, q + 1, end + 1)
        return 0


def feedback_parser() -> FrameParser[Feedback]:
    return FrameParser(Feedback.decode)


def command_parser() -> FrameParser[CommandFrame]:
    return FrameParser(CommandFrame.decode)
