"""A fast path for replay: MCAP messages grouped by topic, read straight out of the checked, decompressed chunks.

The mcap library builds one ``Message`` object per record, and its stream reader parses every message index
(one per channel per chunk) that a conversion never uses. A conversion only needs (topic, times, payload), so
here ``tools.replay.frames`` frames the file (indexes skipped unread, every chunk's size and CRC checked) and
each chunk's message records are sliced with ``struct.unpack_from``, every length checked against the chunk;
channel and metadata records are decoded by the mcap library. Damage and truncation are handled as in ``read``:
what can be trusted is kept, the rest reported.
"""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from mcap.opcode import Opcode
from mcap.records import Channel

from services.recorder.writer import INVALID_FLAG
from tools.replay.frames import CHUNK_DATA, HEADER, Damage, Framer, load, message_fields
from tools.replay.read import ReadReport, open_parts, parse_channel, parse_metadata

_MESSAGE = struct.Struct("<QHIQ")
"""A message record after its opcode byte: length, channel id, sequence, log time (the publish time follows)."""


@dataclass
class TopicGroup:
    """One topic's messages: when the recorder received each (ns) and its payload. The publish time (the
    publisher's own stamp) is not kept: nothing the replay shows is placed by a claim."""

    log_time: list[int] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)


Groups = dict[str, TopicGroup]


@dataclass
class _State:
    name: str
    keep: dict[int, TopicGroup | None] = field(default_factory=dict)
    prefix: str | None = None
    damage: list[Damage] = field(default_factory=list)


def _add_channel(state: _State, groups: Groups, channel: Channel) -> None:
    flagged = channel.metadata.get(INVALID_FLAG) == "true"
    wanted = not flagged and (state.prefix is None or channel.topic.startswith(state.prefix))
    state.keep[channel.id] = groups.setdefault(channel.topic, TopicGroup()) if wanted else None


def _channel_record(state: _State, groups: Groups, body: bytes, offset: int) -> None:
    try:
        _add_channel(state, groups, parse_channel(body))
    except ValueError as error:
        state.damage.append(Damage(state.name, offset, str(error)))


def _chunk(state: _State, groups: Groups, data: bytes, at: int, report: ReadReport) -> None:
    """The records of one checked chunk: messages sliced in place, channels parsed."""
    offset, end = 0, len(data)
    unpack_header, unpack_message = HEADER.unpack_from, _MESSAGE.unpack_from
    keep = state.keep
    message, count = Opcode.MESSAGE, 0
    try:
        while offset < end:
            if data[offset] == message:
                length, channel_id, _, log_time = unpack_message(data, offset + 1)
                body = offset + 9
                offset = body + length
                if length < 22 or offset > end:
                    raise struct.error("a message record longer than its chunk")
                group = keep.get(channel_id)
                if group is None:
                    if channel_id in keep:
                        report.invalid += 1
                    else:
                        report.unusable += 1
                    continue
                group.log_time.append(log_time)
                group.data.append(data[body + 22 : offset])
                count += 1
                continue
            opcode, length = unpack_header(data, offset)
            body = offset + 9
            offset = body + length
            if offset > end:
                raise struct.error("a record longer than its chunk")
            if opcode == Opcode.CHANNEL:
                _channel_record(state, groups, data[body:offset], at)
    except struct.error as error:
        state.damage.append(Damage(state.name, at, f"{error}: the rest of the chunk skipped"))
    report.messages += count


def _message(state: _State, report: ReadReport, body: bytes, offset: int) -> None:
    fields = message_fields(body)
    if fields is None:
        state.damage.append(Damage(state.name, offset, "a message record cut short"))
        return
    channel_id, log_time, _, data = fields
    group = state.keep.get(channel_id)
    if group is None:
        report.invalid += channel_id in state.keep
        report.unusable += channel_id not in state.keep
        return
    group.log_time.append(log_time)
    group.data.append(data)
    report.messages += 1


def read_stream_grouped(
    stream: IO[bytes],
    groups: Groups,
    report: ReadReport,
    name: str,
    size: int | None = None,
    vehicle: str | None = None,
    root: str = "fleet",
) -> None:
    """One stream's messages into ``groups`` (``size`` is accepted for callers that know it)."""
    state = _State(name, prefix=f"{root}/{vehicle}/" if vehicle else None)
    buf = load(stream)
    framer = Framer(buf, name)
    for body in framer.summary_records():
        with contextlib.suppress(ValueError):  # the same channel is inside the data, or the damage found there
            _add_channel(state, groups, parse_channel(body))
    try:
        for opcode, body, offset in framer.units():
            if opcode == CHUNK_DATA:
                _chunk(state, groups, body, offset, report)
            elif opcode == Opcode.CHANNEL:
                _channel_record(state, groups, body, offset)
            elif opcode == Opcode.MESSAGE:
                _message(state, report, body, offset)
            elif opcode == Opcode.METADATA:
                try:
                    record = parse_metadata(body)
                except ValueError as error:
                    state.damage.append(Damage(name, offset, str(error)))
                else:
                    report.metadata[record.name] = dict(record.metadata)
    finally:
        if not isinstance(buf, bytes):
            buf.close()
    framer.report.damage.extend(state.damage)
    report.absorb(name, framer.report)


def read_grouped(paths: Iterable[Path], report: ReadReport, vehicle: str | None = None, root: str = "fleet") -> Groups:
    """Every part (ordered by name), messages grouped by topic in file order."""
    groups: Groups = {}
    for name, stream in open_parts(paths, report):
        read_stream_grouped(stream, groups, report, name, vehicle=vehicle, root=root)
    return groups
