"""Reading recordings: rotated parts in order, truncated files recovered up to their last complete record.

Pure over byte streams: ``read_stream(IO[bytes])`` works on files and ``BytesIO`` alike.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from services.recorder.writer import INVALID_FLAG


@dataclass
class Record:
    topic: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class ReadReport:
    files: list[str] = field(default_factory=list)
    messages: int = 0
    invalid: int = 0
    truncated: list[str] = field(default_factory=list)
    lost_bytes: int = 0
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    """Metadata records by name (the last part's wins)."""

    def describe(self) -> str:
        text = f"{self.messages} messages from {len(self.files)} file(s)"
        if self.invalid:
            text += f", {self.invalid} flagged invalid (skipped)"
        if self.truncated:
            text += (
                f"; truncated: {', '.join(self.truncated)} — recovered up to the last complete chunk, "
                f"{self.lost_bytes} bytes after it lost"
            )
        return text


def read_stream(stream: IO[bytes], report: ReadReport, name: str, size: int | None = None) -> Iterator[Record]:
    """Messages of one MCAP stream, in file order; a truncated tail is noted in ``report``, not raised."""
    channels: dict[int, Channel] = {}
    reader = StreamReader(stream, record_size_limit=1 << 30)
    position = 0
    complete = False
    try:
        for record in reader.records:
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    continue
                if channel.metadata.get(INVALID_FLAG) == "true":
                    report.invalid += 1
                    continue
                report.messages += 1
                yield Record(channel.topic, record.log_time, record.publish_time, record.data)
            elif isinstance(record, Metadata):
                report.metadata[record.name] = dict(record.metadata)
            position = stream.tell() if stream.seekable() else position
        complete = True
    except (McapError, EOFError, ValueError, OSError, KeyError, struct.error, zstandard.ZstdError):
        pass  # a truncated tail: everything before it has been yielded
    if not complete:
        report.truncated.append(name)
        if size is not None:
            report.lost_bytes += max(0, size - position)


def read_files(paths: Iterable[Path], report: ReadReport) -> Iterator[Record]:
    """Every part, ordered by name (parts are named by their start time)."""
    for path in sorted(paths):
        report.files.append(str(path))
        with path.open("rb") as stream:
            yield from read_stream(stream, report, str(path), os.path.getsize(path))


def decode_json(data: bytes) -> dict[str, Any] | None:
    try:
        value = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return None
    return value if isinstance(value, dict) else None
