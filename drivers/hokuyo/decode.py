"""Decode raw SCIP bytes (a capture of what a Hokuyo sent) into JSON-ready dicts.

`sli-decode scip FILE` prints one of these per line. Ranges are metres with None (JSON null)
for every step without a distance: error codes below DMIN, and distances beyond DMAX. Which of
those nulls mean "no object within range" (+inf in a driver's Scan, free space) rather than an
invalid reading is listed in `no_return` (step indices into `ranges`), the same convention as
a recording's `/scan`. DMIN/DMAX, angles and the model's code table come from a PP reply earlier
in the capture; without one, values below 20 mm (the smallest DMIN of the supported models:
every documented error code is below it) are null, no angles are given and there is no
`no_return` (the model, and so the meaning of its codes, is unknown).
"""

from __future__ import annotations

import math
from typing import Any

from sli.drivers.hokuyo.geometry import ScanGeometry
from sli.drivers.hokuyo.parser import ERROR_KINDS, Reply, ReplyParser
from sli.drivers.hokuyo.scip import ScipError, status_meaning

DEFAULT_DMIN_MM = 20


class CaptureDecoder:
    """A capture decoded as it is read: `feed` returns the records of the replies that its
    bytes complete, `finish` the parser's error counts once the capture has ended (a reply cut
    off by the end counts as truncated). Memory stays bounded whatever the capture's size."""

    def __init__(self) -> None:
        self._parser = ReplyParser()
        self._geometry: ScanGeometry | None = None

    def feed(self, data: bytes) -> list[dict[str, Any]]:
        records = []
        for reply in self._parser.feed(data):
            if reply.command == "PP" and reply.parameters:
                try:
                    self._geometry = ScanGeometry.from_pp(reply.parameters)
                except ScipError:
                    self._geometry = None
            records.append(reply_record(reply, self._geometry))
        return records

    def finish(self) -> tuple[list[dict[str, Any]], dict[str, int]]:
        """Records still buffered (none: a SCIP reply is complete only at its blank line) and
        the error counts."""
        parser = self._parser
        errors = {kind: parser.errors[kind] for kind in ERROR_KINDS}
        if parser.mid_reply:
            errors["truncated"] += 1
        errors["garbage_bytes"] = parser.garbage_bytes
        return [], errors


def decode_bytes(data: bytes) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """One dict per intact reply or scan, in order, and the error counts of the parser."""
    decoder = CaptureDecoder()
    records = decoder.feed(data)
    tail, errors = decoder.finish()
    return records + tail, errors


def reply_record(reply: Reply, geometry: ScanGeometry | None = None) -> dict[str, Any]:
    """The JSON-ready fields of one reply (scan fields interpreted with `geometry` if known)."""
    record: dict[str, Any] = {
        "echo": reply.echo.decode("ascii", "replace"),
        "command": reply.command,
        "status": reply.status,
        "status_meaning": status_meaning(reply.command, reply.status),
    }
    if reply.parameters is not None:
        record["parameters"] = dict(reply.parameters)
    if reply.timestamp is not None:
        record["timestamp_ms"] = reply.timestamp
    scan = reply.scan
    if scan is None or reply.timestamp is None:
        return record
    values = reply.values()
    dmin = geometry.dmin_mm if geometry else DEFAULT_DMIN_MM
    dmax = geometry.dmax_mm if geometry else None
    record.update(
        start_step=scan.start,
        end_step=scan.end,
        cluster=scan.cluster,
        steps=len(values),
    )
    if scan.code[0] == "M":
        record.update(interval=scan.interval, remaining=scan.count)
    if geometry is not None:
        angles = geometry.angles(scan.start, len(values), scan.cluster)
        record.update(
            angle_min=float(angles[0]),
            angle_max=float(angles[-1]),
            angle_increment=2 * math.pi * max(scan.cluster, 1) / geometry.ares,
            range_min=geometry.range_min_m,
            range_max=geometry.range_max_m,
        )
    raw = values.tolist()
    record["values"] = raw
    record["ranges"] = [
        None if v < dmin or (dmax is not None and v > dmax) else v / 1000.0 for v in raw
    ]
    if geometry is not None:
        code = geometry.no_return_code
        record["no_return"] = [] if code is None else [i for i, v in enumerate(raw) if v == code]
    return record
