"""A long recording does not grow the recorder's memory: nothing it keeps grows with the number
of chunks it has written (the writer closes a chunk every 0.5 s, 7,200 an hour)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

from sli.drivers.recording import RecordingWriter
from sli.drivers.recording_reader import RecordingReader

TOPICS = [f"/topic/{i}" for i in range(18)]  # about as many as `sli-runtime --record` writes
CHUNKS = 1000


def write_chunk(writer: RecordingWriter, first_ns: int) -> None:
    for i, topic in enumerate(TOPICS):
        writer.write(topic, first_ns + i, b'{"v": 0.25}')
    writer.flush()  # what the 0.5 s timer does: close the chunk, write it out


def test_memory_does_not_grow_with_the_chunks_written(tmp_path: Path) -> None:
    path = tmp_path / "long.mcap"
    writer = RecordingWriter(path, fsync=False)
    for k in range(50):  # channels and schemas registered, caches warm
        write_chunk(writer, k * 1000)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for k in range(50, 50 + CHUNKS):
            write_chunk(writer, k * 1000)
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    writer.close()
    # mcap's writer kept about 3 KB a chunk here (its indexes): 3 MB for these 1,000 chunks
    assert grown < 100 * 1024, f"{grown / CHUNKS:.0f} bytes kept per chunk"
    with RecordingReader(path) as reader:
        assert sum(1 for _ in reader.messages()) == (50 + CHUNKS) * len(TOPICS)
        assert reader.finished
