"""`sli-decode kobuki|scip FILE`: decode raw captured device bytes into JSON lines.

One JSON object per Kobuki frame or SCIP reply on stdout; the parser's error counts as one JSON
object on stderr. Users debug captures with it; the codecs are the drivers' own. The file is
read and decoded in blocks, so a capture of any size (or an endless one, a device node) takes
bounded memory.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Protocol

from sli.options.parser import OneLineParser

READ_BYTES = 64 * 1024


class Decoder(Protocol):
    def feed(self, data: bytes) -> list[dict[str, Any]]: ...

    def finish(self) -> tuple[list[dict[str, Any]], dict[str, int]]: ...


def _decoder(protocol: str) -> Decoder:
    if protocol == "kobuki":
        from sli.drivers.kobuki.decode import CaptureDecoder
    else:
        from sli.drivers.hokuyo.decode import CaptureDecoder
    return CaptureDecoder()


class CaptureError(Exception):
    """The capture could not be read; the message is one line."""


def _blocks(path: Path) -> Iterator[bytes]:
    try:
        with path.open("rb") as capture:
            while block := capture.read(READ_BYTES):
                yield block
    except OSError as exc:
        raise CaptureError(f"cannot read {path}: {exc.strerror or exc}") from None


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(
        prog="sli-decode",
        description="Decode raw Kobuki or Hokuyo SCIP 2.0 bytes (a serial capture) into JSON "
        "lines: one object per frame/reply on stdout, error counts on stderr.",
    )
    parser.add_argument("protocol", choices=["kobuki", "scip"], help="which device's protocol")
    parser.add_argument("file", type=Path, help="raw bytes as read from the serial port")
    args = parser.parse_args(argv)
    decoder = _decoder(args.protocol)
    count = 0

    def write(records: list[dict[str, Any]]) -> None:
        nonlocal count
        for record in records:
            sys.stdout.write(json.dumps(record, allow_nan=False) + "\n")
        count += len(records)

    try:
        for block in _blocks(args.file):
            write(decoder.feed(block))
    except CaptureError as exc:
        print(f"sli-decode: {exc}", file=sys.stderr)
        return 2
    tail, errors = decoder.finish()
    write(tail)
    print(json.dumps({"records": count, "errors": errors}), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
