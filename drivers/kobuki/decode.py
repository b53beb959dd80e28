"""Decode captured Kobuki bytes into JSON-ready records (the `sli-decode kobuki` back end)."""

from __future__ import annotations

from typing import Any

from sli.drivers.kobuki.codec import Feedback
from sli.drivers.kobuki.parser import feedback_parser


class CaptureDecoder:
    """A capture decoded as it is read: `feed` returns the records of the frames that its
    bytes complete, `finish` the rest and the parser's counts once the capture has ended.
    Memory stays bounded whatever the capture's size."""

    def __init__(self) -> None:
        self._parser = feedback_parser()

    def feed(self, data: bytes) -> list[dict[str, Any]]:
        return [_record(frame) for frame in self._parser.feed(data)]

    def finish(self) -> tuple[list[dict[str, Any]], dict[str, int]]:
        parser = self._parser
        records = [_record(frame) for frame in parser.finish()]
        return records, {"frames": parser.frames, **parser.counters.as_dict()}


def decode_bytes(data: bytes) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """One dict per feedback frame (every decoded record, raw fields and SI values; unknown and
    malformed records as hex) and the parser's error counts. Never raises on bad bytes."""
    decoder = CaptureDecoder()
    records = decoder.feed(data)
    tail, counts = decoder.finish()
    return records + tail, counts


def _record(frame: Feedback) -> dict[str, Any]:
    record = frame.to_dict()
    del record["stamp_ns"]  # a capture file has no host stamps
    return record
