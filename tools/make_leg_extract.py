"""Write tests/data/real/laser/legs/extract.bag: a few real scans of the held-out leg recordings.

The first POSITIVE scans of positive_7_extracted.bag (with their /leg_cluster_positions) and the
last NEGATIVE scans of /right_scan in negative_2.bag (the held-out part), messages copied as
they are. Needs the bags in $SLI_SHARED_DATA/laser/legs (default ../shared/data).

    .venv/bin/python tools/make_leg_extract.py
"""

from __future__ import annotations

import os
from pathlib import Path

from rosbags.rosbag1 import Reader, Writer

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("SLI_SHARED_DATA", ROOT / ".." / "shared" / "data"))
OUT = ROOT / "tests" / "data" / "real" / "laser" / "legs" / "extract.bag"
POSITIVE, NEGATIVE = 30, 30


def main() -> None:
    legs = SHARED / "laser" / "legs"
    OUT.unlink(missing_ok=True)
    with Writer(OUT) as writer:
        conns = {}

        def copy(reader: Reader, topic: str, items) -> None:
            src = next(c for c in reader.connections if c.topic == topic)
            if topic not in conns:
                conns[topic] = writer.add_connection(
                    topic, src.msgtype, msgdef=src.msgdef.data, md5sum=src.digest
                )
            for _, t, raw in items:
                writer.write(conns[topic], t, raw)

        with Reader(legs / "positive_7_extracted.bag") as reader:
            wanted = [c for c in reader.connections if c.topic != "/visualization_marker_array"]
            messages = list(reader.messages(connections=wanted))[: 2 * POSITIVE]
            for conn, t, raw in messages:
                copy(reader, conn.topic, [(conn, t, raw)])
        with Reader(legs / "negative_2.bag") as reader:
            wanted = [c for c in reader.connections if c.topic == "/right_scan"]
            copy(reader, "/right_scan", list(reader.messages(connections=wanted))[-NEGATIVE:])
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
