"""A fast path for replay: MCAP messages grouped by topic, read straight out of the decompressed chunks.

The mcap library builds one ``Message`` object per record, and its stream reader parses every message index
(one per channel per chunk) that a conversion never uses. A conversion only needs (topic, times, payload), so
here the top-level records are framed by opcode and length (indexes skipped unread), each chunk is decompressed
once and its message records are sliced with ``struct.unpack_from``; channel and metadata records are still
decoded by the mcap library. Truncation is handled as in ``read``: everything before the cut is kept and the
loss reported.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata

from services.recorder.writer import INVALID_FLAG
from tools.replay.read import ReadReport

MAGIC = b"\x89MCAP0\r\n"
_HEADER = struct.Struct("<BQ")
_CHUNK = struct.Struct("<QQQII")
"""A chunk record's body up to its compression name: start, end, uncompressed size, CRC, name length."""
_SKIPPED = frozenset({Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.STATISTICS, Opcode.SUMMARY_OFFSET})
_MESSAGE = struct.Struct("<QHIQQ")
"""A message record after its opcode byte: length, channel id, sequence, log time, publish time."""


@dataclass
class TopicGroup:
    log_time: list[int] = field(default_factory=list)
    publish_time: list[int] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)


Groups = dict[str, TopicGroup]


@dataclass
class _State:
    channels: dict[int, Channel] = field(default_factory=dict)
    keep: dict[int, TopicGroup | None] = field(default_factory=dict)
    prefix: str | None = None


def _add_channel(state: _State, groups: Groups, channel: Channel) -> None:
    state.channels[channel.id] = channel
    flagged = channel.metadata.get(INVALID_FLAG) == "true"
    wanted = not flagged and (state.prefix is None or channel.topic.startswith(state.prefix))
    state.keep[channel.id] = groups.setdefault(channel.topic, TopicGroup()) if wanted else None


def _chunk(state: _State, groups: Groups, chunk: Chunk, report: ReadReport) -> None:
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "":
        data = chunk.data
    else:  # lz4 and anything else: let the library decode the records
        from mcap.stream_reader import breakup_chunk

        for record in breakup_chunk(chunk):
            if isinstance(record, Channel):
                _add_channel(state, groups, record)
            elif isinstance(record, Message):
                _message(state, report, record.channel_id, record.log_time, record.publish_time, record.data)
        return
    offset, end = 0, len(data)
    unpack_header, unpack_message = _HEADER.unpack_from, _MESSAGE.unpack_from
    keep = state.keep
    message, count = Opcode.MESSAGE, 0
    while offset < end:
        if data[offset] == message:
            length, channel_id, _, log_time, publish_time = unpack_message(data, offset + 1)
            body = offset + 9
            offset = body + length
            group = keep.get(channel_id)
            if group is None:
                report.invalid += channel_id in keep
                continue
            group.log_time.append(log_time)
            group.publish_time.append(publish_time)
            group.data.append(data[body + 22 : offset])
            count += 1
            continue
        opcode, length = unpack_header(data, offset)
        body = offset + 9
        offset = body + length
        if opcode == Opcode.CHANNEL:
            _add_channel(state, groups, Channel.read(ReadDataStream(BytesIO(data[body:offset]))))
    report.messages += count


def _message(state: _State, report: ReadReport, channel_id: int, log_time: int, publish_time: int, data: bytes) -> None:
    group = state.keep.get(channel_id)
    if group is None:
        report.invalid += channel_id in state.keep
        return
    group.log_time.append(log_time)
    group.publish_time.append(publish_time)
    group.data.append(data)
    report.messages += 1


def _records(stream: IO[bytes], limit: int) -> Iterator[tuple[int, bytes | None]]:
    """(opcode, body) of each top-level record up to the footer; indexes and statistics are skipped unread
    (body ``None``)."""
    end = None
    if stream.seekable():
        start = stream.tell()
        end = stream.seek(0, os.SEEK_END)
        stream.seek(start)
    if stream.read(len(MAGIC)) != MAGIC:
        raise McapError("not an MCAP file (bad magic)")
    while True:
        header = stream.read(_HEADER.size)
        if len(header) < _HEADER.size:
            raise EOFError("the file ends inside a record header")
        opcode, length = _HEADER.unpack(header)
        if length > limit:
            raise McapError(f"record of {length} bytes exceeds the limit")
        if opcode in _SKIPPED and end is not None:
            if stream.tell() + length > end:
                raise EOFError("the file ends inside a record")
            stream.seek(length, os.SEEK_CUR)
            yield opcode, None
            continue
        body = stream.read(length)
        if len(body) < length:
            raise EOFError("the file ends inside a record")
        if opcode == Opcode.FOOTER:
            return
        yield opcode, body


def _chunk_record(body: bytes) -> Chunk:
    start, end, size, crc, name_length = _CHUNK.unpack_from(body)
    offset = _CHUNK.size
    compression = body[offset : offset + name_length].decode()
    offset += name_length
    (data_length,) = struct.unpack_from("<Q", body, offset)
    offset += 8
    data = body[offset : offset + data_length]
    if len(data) < data_length:
        raise EOFError("a chunk shorter than its length")
    return Chunk(
        message_start_time=start,
        message_end_time=end,
        uncompressed_size=size,
        uncompressed_crc=crc,
        compression=compression,
        data=data,
    )


def _record(state: _State, groups: Groups, report: ReadReport, opcode: int, body: bytes) -> None:
    if opcode == Opcode.CHUNK:
        _chunk(state, groups, _chunk_record(body), report)
    elif opcode == Opcode.CHANNEL:
        _add_channel(state, groups, Channel.read(ReadDataStream(BytesIO(body))))
    elif opcode == Opcode.MESSAGE:
        channel_id, _, log_time, publish_time = struct.unpack_from("<HIQQ", body)
        _message(state, report, channel_id, log_time, publish_time, body[22:])
    elif opcode == Opcode.METADATA:
        record = Metadata.read(ReadDataStream(BytesIO(body)))
        report.metadata[record.name] = dict(record.metadata)


def read_stream_grouped(
    stream: IO[bytes],
    groups: Groups,
    report: ReadReport,
    name: str,
    size: int | None = None,
    vehicle: str | None = None,
    root: str = "fleet",
) -> None:
    state = _State(prefix=f"{root}/{vehicle}/" if vehicle else None)
    position = 0
    try:
        for opcode, body in _records(stream, 1 << 30):
            if body is not None:
                _record(state, groups, report, opcode, body)
            position = stream.tell() if stream.seekable() else position
        return
    except (McapError, EOFError, ValueError, OSError, KeyError, struct.error, zstandard.ZstdError):
        pass  # a truncated tail: everything before it is in ``groups``
    report.truncated.append(name)
    if size is not None:
        report.lost_bytes += max(0, size - position)


def read_grouped(paths: Iterable[Path], report: ReadReport, vehicle: str | None = None, root: str = "fleet") -> Groups:
    """Every part (ordered by name), messages grouped by topic in file order."""
    groups: Groups = {}
    for path in sorted(paths):
        report.files.append(str(path))
        with path.open("rb") as stream:
            read_stream_grouped(stream, groups, report, str(path), os.path.getsize(path), vehicle, root)
    return groups
