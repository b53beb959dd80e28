"""`sli-decode kobuki|scip FILE`: decode raw captured device bytes into JSON lines.

One JSON object per Kobuki frame or SCIP reply on stdout; the parser's error counts as one JSON
object on stderr. Users debug captures with it; the codecs are the drivers' own.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path


def _decoder(protocol: str) -> Callable[[bytes], tuple[list[dict], dict[str, int]]]:
    if protocol == "kobuki":
        from sli.drivers.kobuki.decode import decode_bytes
    else:
        from sli.drivers.hokuyo.decode import decode_bytes
    return decode_bytes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="sli-decode",
        description="Decode raw Kobuki or Hokuyo SCIP 2.0 bytes (a serial capture) into JSON "
        "lines: one object per frame/reply on stdout, error counts on stderr.",
    )
    parser.add_argument("protocol", choices=["kobuki", "scip"], help="which device's protocol")
    parser.add_argument("file", type=Path, help="raw bytes as read from the serial port")
    args = parser.parse_args(argv)
    try:
        data = args.file.read_bytes()
    except OSError as exc:
        print(f"sli-decode: cannot read {args.file}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    records, errors = _decoder(args.protocol)(data)
    out = sys.stdout
    for record in records:
        out.write(json.dumps(record, allow_nan=False) + "\n")
    print(json.dumps({"records": len(records), "errors": errors}), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
