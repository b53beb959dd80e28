"""Read a recording front to back, whole or cut short.

The reader never needs the summary at the end of the file: it walks the records in order, so a
recording whose writer was killed, or a copy truncated anywhere, yields every message of every
intact chunk and then stops (`truncated` tells). A file that is not MCAP at all is refused.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from sli.drivers.recording_format import RecordingError

MAGIC = b"\x89MCAP0\r\n"
RECORD_SIZE_LIMIT = 1 << 30  # a damaged length field must not allocate more than this

# What a cut or damaged record raises inside the mcap reader.
_CUT = (McapError, struct.error, ValueError, RuntimeError, zstandard.ZstdError, MemoryError)


@dataclass(frozen=True)
class ChannelInfo:
    id: int
    topic: str
    encoding: str
    schema: str  # schema name, "" when the channel has none
    metadata: dict[str, str]


@dataclass(frozen=True)
class RecordedMessage:
    channel: ChannelInfo
    log_time_ns: int
    data: bytes


class RecordingReader:
    """`messages()` yields the recording's messages in file order (the writer's order)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._file: IO[bytes] = open(self.path, "rb")  # noqa: SIM115
        except OSError as e:
            raise RecordingError(f"cannot read {self.path}: {e.strerror or e}") from None
        if self._file.read(len(MAGIC)) != MAGIC:
            self._file.close()
            raise RecordingError(f"{self.path} is not an MCAP recording")
        self._file.seek(0)
        self.truncated = False  # set when the records ended before the footer
        self.finished = False  # set when the footer was read
        self.channels: dict[int, ChannelInfo] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self._schemas: dict[int, str] = {}

    def messages(self) -> Iterator[RecordedMessage]:
        reader = StreamReader(self._file, validate_crcs=True, record_size_limit=RECORD_SIZE_LIMIT)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                self.finished = True
                return
            except _CUT:
                self.truncated = True
                return
            if isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is not None:
                    yield RecordedMessage(channel, record.log_time, record.data)
            elif isinstance(record, Channel):
                self.channels[record.id] = ChannelInfo(
                    record.id,
                    record.topic,
                    record.message_encoding,
                    self._schemas.get(record.schema_id, ""),
                    dict(record.metadata),
                )
            elif isinstance(record, Schema):
                self._schemas[record.id] = record.name
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Footer):
                self.finished = True
                return

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> RecordingReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class TopicSummary:
    schema: str
    encoding: str
    messages: int = 0
    bytes: int = 0


@dataclass
class RecordingSummary:
    path: Path
    finished: bool  # closed properly (summary and footer written)
    truncated: bool  # cut short: everything before the cut is still there
    start_ns: int | None
    end_ns: int | None
    topics: dict[str, TopicSummary] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


def summarize(path: str | os.PathLike[str]) -> RecordingSummary:
    """Topics, counts and time span of a recording, read the same way replay reads it."""
    with RecordingReader(path) as reader:
        topics: dict[str, TopicSummary] = {}
        start = end = None
        for msg in reader.messages():
            ch = msg.channel
            t = topics.get(ch.topic)
            if t is None:
                t = topics[ch.topic] = TopicSummary(ch.schema, ch.encoding)
            t.messages += 1
            t.bytes += len(msg.data)
            start = msg.log_time_ns if start is None else min(start, msg.log_time_ns)
            end = msg.log_time_ns if end is None else max(end, msg.log_time_ns)
        return RecordingSummary(
            reader.path, reader.finished, reader.truncated, start, end, topics, reader.metadata
        )
