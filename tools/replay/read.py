"""Reading recordings: rotated parts in order; truncated, damaged or crafted files read as far as they can be
trusted (``tools.replay.frames``), with what was lost reported, never raised.

Pure over byte streams: ``read_stream(IO[bytes])`` works on files and ``BytesIO`` alike.
"""

from __future__ import annotations

import contextlib
import json
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Metadata

from services.recorder.writer import INVALID_FLAG
from tools.replay.frames import CHUNK_DATA, Buffer, Damage, Framer, FrameReport, inner_records, load, message_fields

DAMAGE_LINES = 20
"""Damage lines said per run at most (the rest are counted)."""
RECORD_ERRORS = (McapError, EOFError, ValueError, UnicodeDecodeError, KeyError, IndexError, TypeError, struct.error)
"""What the mcap library's record parsers raise on a record that passed framing but not parsing."""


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
    """Messages the recorder flagged as failing their schema (skipped)."""
    unusable: int = 0
    """Messages whose payload the reader could not use (not a valid message of its topic)."""
    truncated: list[str] = field(default_factory=list)
    lost_bytes: int = 0
    damage: list[Damage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    """Metadata records by name (the last part's wins)."""
    duplicates: int = 0
    """Messages more than one recorder had, kept once (not in ``messages``)."""
    merge_lines: list[str] = field(default_factory=list)
    """What merging several recorders' files added, one line per recorder (``tools.replay.merge``)."""

    def absorb(self, name: str, framing: FrameReport) -> None:
        """What framing one file found: damage, a truncated tail, bytes lost."""
        self.damage.extend(framing.damage)
        self.lost_bytes += framing.lost_bytes
        if framing.truncated_at is not None:
            self.truncated.append(name)

    def describe(self) -> str:
        text = f"{self.messages} messages from {len(self.files)} file(s)"
        if self.merge_lines:
            text += f" of {len(self.merge_lines) + 1} recorders, {self.duplicates} recorded twice kept once"
        if self.invalid:
            text += f", {self.invalid} flagged invalid (skipped)"
        if self.unusable:
            text += f", {self.unusable} unusable payloads (skipped)"
        if self.damage:
            text += f"; {len(self.damage)} damaged part(s) skipped (first: {self.damage[0]})"
        if self.truncated:
            text += (
                f"; truncated: {', '.join(self.truncated)} — recovered up to the last complete chunk, "
                f"{self.lost_bytes} bytes after it lost"
            )
        return text

    def damage_lines(self) -> list[str]:
        """One line per damaged part (at most ``DAMAGE_LINES``, then how many more)."""
        lines = [str(d) for d in self.damage[:DAMAGE_LINES]]
        if len(self.damage) > DAMAGE_LINES:
            lines.append(f"… and {len(self.damage) - DAMAGE_LINES} more damaged parts")
        return lines


def parse_channel(body: bytes) -> Channel:
    """A channel record (``ValueError`` for one that does not parse or whose fields are not what they claim)."""
    try:
        channel: Channel = Channel.read(ReadDataStream(BytesIO(body)))
    except RECORD_ERRORS as error:
        raise ValueError(f"unreadable channel record ({error})") from None
    if not isinstance(channel.topic, str) or not isinstance(channel.metadata, dict):
        raise ValueError("a channel record with fields of the wrong type")
    return channel


def parse_metadata(body: bytes) -> Metadata:
    try:
        record: Metadata = Metadata.read(ReadDataStream(BytesIO(body)))
    except RECORD_ERRORS as error:
        raise ValueError(f"unreadable metadata record ({error})") from None
    return record


def read_buffer(buf: Buffer, report: ReadReport, name: str, include_invalid: bool = False) -> Iterator[Record]:
    """Messages of one file in memory, in file order (damage, truncation and loss noted in ``report``);
    ``include_invalid``: also those the recorder flagged as failing their schema (evidence, to count)."""
    framer = Framer(buf, name)
    channels: dict[int, Channel] = {}
    for body in framer.summary_records():
        with contextlib.suppress(ValueError):  # the same channel is inside the data, or the damage found there
            channel = parse_channel(body)
            channels[channel.id] = channel

    def use(opcode: int, body: bytes, offset: int) -> Record | None:
        if opcode == Opcode.MESSAGE:
            fields = message_fields(body)
            if fields is None:
                framer.report.damage.append(Damage(name, offset, "a message record cut short"))
                return None
            channel = channels.get(fields[0])
            if channel is None:
                report.unusable += 1
                return None
            if channel.metadata.get(INVALID_FLAG) == "true":
                report.invalid += 1
                if not include_invalid:
                    return None
            report.messages += 1
            return Record(channel.topic, fields[1], fields[2], fields[3])
        try:
            if opcode == Opcode.CHANNEL:
                channel = parse_channel(body)
                channels[channel.id] = channel
            elif opcode == Opcode.METADATA:
                record = parse_metadata(body)
                report.metadata[record.name] = dict(record.metadata)
        except ValueError as error:
            framer.report.damage.append(Damage(name, offset, str(error)))
        return None

    for opcode, body, offset in framer.units():
        if opcode == CHUNK_DATA:
            for inner, record_body in inner_records(body, offset, name, framer.report.damage):
                if (record := use(inner, record_body, offset)) is not None:
                    yield record
        elif (record := use(opcode, body, offset)) is not None:
            yield record
    report.absorb(name, framer.report)


def read_stream(
    stream: IO[bytes], report: ReadReport, name: str, size: int | None = None, include_invalid: bool = False
) -> Iterator[Record]:
    """Messages of one MCAP stream, in file order; a truncated or damaged part is noted in ``report``, not
    raised. ``size`` is accepted for callers that know it (the stream is read whole either way)."""
    buf = load(stream)
    try:
        yield from read_buffer(buf, report, name, include_invalid)
    finally:
        if not isinstance(buf, bytes):
            buf.close()


def open_parts(paths: Iterable[Path], report: ReadReport) -> Iterator[tuple[str, IO[bytes]]]:
    """Each part open, ordered by name (parts are named by their start time); a file that cannot be opened is
    damage, not an error. Each stream is closed when the next is asked for."""
    for path in sorted(paths):
        report.files.append(str(path))
        try:
            stream = path.open("rb")
        except OSError as error:
            report.damage.append(Damage(str(path), 0, f"cannot open: {error.strerror or error}"))
            continue
        with stream:
            yield str(path), stream


def read_files(paths: Iterable[Path], report: ReadReport, include_invalid: bool = False) -> Iterator[Record]:
    """Every part's messages, in order (see ``open_parts``)."""
    for name, stream in open_parts(paths, report):
        yield from read_stream(stream, report, name, include_invalid=include_invalid)


def decode_json(data: bytes) -> dict[str, Any] | None:
    try:
        value = json.loads(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    return value if isinstance(value, dict) else None
