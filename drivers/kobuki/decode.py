"""Decode captured Kobuki bytes into JSON-ready records (the `sli-decode kobuki` back end)."""

from __future__ import annotations

from typing import Any

from sli.drivers.kobuki.parser import feedback_parser


def decode_bytes(data: bytes) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """One dict per feedback frame (every decoded record, raw fields and SI values; unknown and
    malformed records as hex) and the parser's error counts. Never raises on bad bytes."""
    parser = feedback_parser()
    frames = parser.feed(data)
    frames += parser.finish()
    records = []
    for frame in frames:
        record = frame.to_dict()
        del record["stamp_ns"]  # a capture file has no host stamps
        records.append(record)
    return records, {"frames": parser.frames, **parser.counters.as_dict()}
