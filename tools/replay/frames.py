"""MCAP framing for recordings that cannot be trusted: every record bounded, every chunk checked, damage skipped.

A recording may be truncated (a killed recorder), damaged (a bad disk, a bad copy) or crafted. This module frames
the top-level records of one file held in memory (``bytes`` or an ``mmap``) and never trusts a length, a size or
a checksum it has not checked::

    magic ┃ op u8 │ len u64 │ body … ┃ op │ len │ body ┃ … ┃ FOOTER ┃ magic
            CHUNK body: start u64, end u64, size u64, crc u32, compression str, records (u64 len + bytes)

- a record whose opcode is unknown or whose length runs past the file is damage: framing resumes at the next
  offset that holds a plausible chunk (its lengths agree to the byte) or metadata record;
- a chunk that declares more than ``max_chunk`` bytes decompressed, whose zstd/lz4 frame disagrees with it,
  or whose CRC does not match, is skipped whole;
- a record that runs past the end with nothing plausible after it is a truncated tail (the recorder was killed):
  everything before it is kept and the bytes after it reported lost.

Each damage is one ``Damage`` (file, offset, what); the readers go on with the rest of the file.
"""

from __future__ import annotations

import mmap
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO

import zstandard
from mcap.opcode import Opcode

MAGIC = b"\x89MCAP0\r\n"
HEADER = struct.Struct("<BQ")
CHUNK_HEAD = struct.Struct("<QQQII")
"""A chunk record's body up to its compression name: start, end, uncompressed size, CRC, name length."""
MESSAGE_HEAD = struct.Struct("<HIQQ")
"""A message record's body up to its data: channel id, sequence, log time, publish time."""
KNOWN = frozenset(int(op) for op in Opcode)
DATA_SECTION = frozenset(
    int(op)
    for op in (
        Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK, Opcode.MESSAGE_INDEX,
        Opcode.METADATA, Opcode.ATTACHMENT, Opcode.DATA_END, Opcode.FOOTER,
    )
)  # fmt: skip
"""What may stand between the magic and the summary."""
LAYOUTS: dict[int, str] = {
    Opcode.HEADER: "ss",
    Opcode.SCHEMA: "2sss",
    Opcode.CHANNEL: "22sss",
    Opcode.METADATA: "ss",
}
"""Records checked field by field: ``2`` a u16, ``s`` a u32 length and its bytes (strings, maps, data)."""
MAX_CHUNK = 64 * 1024 * 1024
"""Bytes a chunk may declare decompressed (forkfleet's recorder writes 1 MiB chunks)."""
MAX_RECORD = 1 << 31
COMPRESSIONS = ("", "zstd", "lz4")
CHUNK_DATA = -1
"""The pseudo-opcode of a chunk's checked, decompressed records in ``Framer.units``."""
Buffer = bytes | mmap.mmap


def load(stream: IO[bytes]) -> Buffer:
    """A whole stream in memory: a file is mapped (read-only, paged in as it is read), anything else read."""
    try:
        fileno = stream.fileno()
    except (OSError, AttributeError, ValueError):
        return stream.read()
    try:
        return mmap.mmap(fileno, 0, access=mmap.ACCESS_READ)
    except (ValueError, OSError):  # an empty file, a pipe
        return stream.read()


@dataclass(frozen=True)
class Damage:
    file: str
    offset: int
    what: str

    def __str__(self) -> str:
        return f"{self.file} at byte {self.offset}: {self.what}"


@dataclass
class FrameReport:
    """What framing one file found, beyond its records."""

    damage: list[Damage] = field(default_factory=list)
    truncated_at: int | None = None
    lost_bytes: int = 0
    complete: bool = False


class ChunkError(ValueError):
    """A chunk that cannot be used as it is; the message says why."""


def decompress_chunk(body: bytes, max_chunk: int = MAX_CHUNK) -> bytes:
    """The checked, decompressed records of one chunk record's body (``ChunkError`` if it cannot be trusted)."""
    if len(body) < CHUNK_HEAD.size:
        raise ChunkError("chunk header cut short")
    _, _, size, crc, name_length = CHUNK_HEAD.unpack_from(body)
    offset = CHUNK_HEAD.size
    if name_length > 16 or offset + name_length + 8 > len(body):
        raise ChunkError(f"chunk compression name of {name_length} bytes")
    compression = body[offset : offset + name_length].decode("ascii", errors="replace")
    offset += name_length
    (data_length,) = struct.unpack_from("<Q", body, offset)
    offset += 8
    if offset + data_length != len(body):
        raise ChunkError(f"chunk data of {data_length} bytes in a record of {len(body)}")
    if compression not in COMPRESSIONS:
        raise ChunkError(f"unknown chunk compression {compression!r}")
    if size > max_chunk:
        raise ChunkError(f"chunk declares {size} bytes decompressed (the limit is {max_chunk})")
    data = body[offset:]
    if compression == "zstd":
        out = _zstd(data, size)
    elif compression == "lz4":
        out = _lz4(data, size)
    else:
        out = data
    if len(out) != size:
        raise ChunkError(f"chunk decompresses to {len(out)} bytes, declares {size}")
    if crc != 0 and zlib.crc32(out) != crc:
        raise ChunkError("chunk CRC mismatch")
    return out


def _zstd(data: bytes, size: int) -> bytes:
    try:
        declared = zstandard.frame_content_size(data)
    except zstandard.ZstdError as error:
        raise ChunkError(f"not a zstd frame ({error})") from None
    if declared not in (-1, size):
        raise ChunkError(f"zstd frame declares {declared} bytes, the chunk {size}")
    try:
        return zstandard.decompress(data, max_output_size=size)
    except zstandard.ZstdError as error:
        raise ChunkError(f"zstd: {error}") from None


def _lz4(data: bytes, size: int) -> bytes:
    try:
        import lz4.frame
    except ImportError:
        raise ChunkError("an lz4 chunk, and the lz4 package is not installed") from None

    try:
        out: bytes = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size)
    except RuntimeError as error:
        raise ChunkError(f"lz4: {error}") from None
    return out


class Framer:
    """The top-level records of one MCAP file in memory, checked (see the module's docstring)."""

    def __init__(self, buf: Buffer, name: str, max_chunk: int = MAX_CHUNK) -> None:
        self.buf = buf
        self.name = name
        self.max_chunk = max_chunk
        self.report = FrameReport()

    def _damage(self, offset: int, what: str) -> None:
        self.report.damage.append(Damage(self.name, offset, what))

    def units(self) -> Iterator[tuple[int, bytes, int]]:
        """(opcode, body, offset) of each data-section record to use; a chunk comes as (``CHUNK_DATA``, its
        records, offset). Message indexes are checked and skipped; the summary section is not read here."""
        buf, end = self.buf, len(self.buf)
        if buf[: len(MAGIC)] == MAGIC:
            pos = len(MAGIC)
        else:
            self._damage(0, "not an MCAP file (bad magic)")
            found = self._resync(0)
            if found is None:
                self.report.lost_bytes = end
                return
            pos = found
        chunked = False
        previous = pos
        """Where the last record that framed began: a damaged length there put ``pos`` inside the next record,
        so the search for a plausible record starts just after it, not after ``pos``."""
        while pos < end:
            if pos + HEADER.size > end:
                self._truncated(pos)
                return
            opcode, length = HEADER.unpack_from(buf, pos)
            body_at, next_pos = pos + HEADER.size, pos + HEADER.size + length
            if length > MAX_RECORD or next_pos > end or not self._well_formed(opcode, pos, length):
                found = self._resync(min(pos, previous + HEADER.size) + 1)
                if found is not None and found <= previous:
                    found = self._resync(pos + 1)
                if found is None and opcode in DATA_SECTION and next_pos > end:
                    self._truncated(pos)
                    return
                if found is None:
                    self._damage(pos, f"unreadable record (opcode {opcode:#04x}, {length} bytes); the rest skipped")
                    self.report.lost_bytes += end - pos
                    return
                self._damage(pos, f"unreadable record (opcode {opcode:#04x}); framing resumed at byte {found}")
                previous = pos = found
                continue
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                self.report.complete = self.footer() is not None
                if not self.report.complete:
                    self._truncated(next_pos)
                return
            if opcode == Opcode.CHUNK:
                chunked = True
                try:
                    yield CHUNK_DATA, decompress_chunk(buf[body_at:next_pos], self.max_chunk), pos
                except ChunkError as error:
                    self._damage(pos, f"{error}: chunk skipped")
            elif opcode == Opcode.MESSAGE and chunked:
                # A chunked file keeps its messages in chunks: one outside them is a damaged index record
                # (0x07 is one bit from 0x05), and has no CRC to vouch for it.
                self._damage(pos, "a message outside any chunk in a chunked file: skipped")
            elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA, Opcode.MESSAGE, Opcode.METADATA):
                yield opcode, buf[body_at:next_pos], pos
            previous, pos = pos, next_pos
        self._truncated(end)  # no footer: the file ends after a whole record (a killed writer's last flush)

    def footer(self) -> int | None:
        """The summary section's offset from a valid footer at the end of the file (0: no summary), or None."""
        buf, end = self.buf, len(self.buf)
        at = end - len(MAGIC) - HEADER.size - 20
        if at < len(MAGIC) or buf[end - len(MAGIC) :] != MAGIC:
            return None
        opcode, length = HEADER.unpack_from(buf, at)
        if opcode != Opcode.FOOTER or length != 20:
            return None
        (start,) = struct.unpack_from("<Q", buf, at + HEADER.size)
        return start if start == 0 or len(MAGIC) <= start < at else None

    def _well_formed(self, opcode: int, pos: int, length: int) -> bool:
        """Whether a data-section record's fields agree with its length (a damaged length or opcode seldom does)."""
        buf, body = self.buf, pos + HEADER.size
        limit = body + length
        if opcode == Opcode.CHUNK:
            if length < CHUNK_HEAD.size + 8:
                return False
            start, stop, _, _, name_length = CHUNK_HEAD.unpack_from(buf, body)
            if name_length > 16 or start > stop:  # the declared size is checked when the chunk is used
                return False
            at = body + CHUNK_HEAD.size + name_length
            if at + 8 > limit:
                return False
            name = buf[body + CHUNK_HEAD.size : at].decode("ascii", "replace")
            (data_length,) = struct.unpack_from("<Q", buf, at)
            return bool(at + 8 + data_length == limit and name in COMPRESSIONS)
        if opcode == Opcode.MESSAGE_INDEX:
            if length < 6:
                return False
            (size,) = struct.unpack_from("<I", buf, body + 2)
            return bool(size == length - 6 and size % 16 == 0)
        if opcode == Opcode.MESSAGE:
            return length >= MESSAGE_HEAD.size
        if opcode == Opcode.DATA_END:
            return length == 4
        layout = LAYOUTS.get(opcode)
        if layout is None:
            at_end = pos == len(buf) - len(MAGIC) - HEADER.size - 20
            return opcode == Opcode.ATTACHMENT or (opcode == Opcode.FOOTER and at_end and self.footer() is not None)
        return self._fills(body, limit, layout)

    def _fills(self, at: int, limit: int, layout: str) -> bool:
        """Fields laid out as ``layout`` (``2``: a u16; ``s``: a u32 length and as many bytes) fill [at, limit)."""
        buf = self.buf
        for kind in layout:
            if kind == "2":
                at += 2
                continue
            if at + 4 > limit:
                return False
            (size,) = struct.unpack_from("<I", buf, at)
            at += 4 + size
            if at > limit:
                return False
        return at == limit

    def summary_records(self, wanted: int = Opcode.CHANNEL) -> Iterator[bytes]:
        """Bodies of the summary section's records of one kind (its channels: they let messages be read whose
        channel record was in a damaged chunk). Nothing for a file without a valid footer."""
        buf, end = self.buf, len(self.buf)
        start = self.footer()
        if not start:
            return
        footer = end - len(MAGIC) - HEADER.size - 20
        pos = start
        while pos + HEADER.size <= footer:
            opcode, length = HEADER.unpack_from(buf, pos)
            if opcode not in KNOWN or pos + HEADER.size + length > footer:
                # A damaged record in the summary: look for the next record of the wanted kind.
                found = buf.find(bytes([wanted]), pos + 1, footer)
                if found < 0:
                    return
                pos = found
                continue
            if opcode == wanted:
                yield buf[pos + HEADER.size : pos + HEADER.size + length]
            pos += HEADER.size + length

    def _truncated(self, pos: int) -> None:
        self.report.truncated_at = pos
        self.report.lost_bytes += len(self.buf) - pos

    def _resync(self, start: int) -> int | None:
        """The next offset after ``start`` that holds a plausible chunk or metadata record, or ``None``."""
        buf = self.buf
        end = len(buf)
        pos = start
        while True:
            chunk = buf.find(b"\x06", pos)
            meta = buf.find(b"\x0c", pos)
            candidates = [c for c in (chunk, meta) if c >= 0]
            if not candidates:
                return None
            pos = min(candidates)
            if self._plausible(pos, end):
                return pos
            pos += 1

    def _plausible(self, pos: int, end: int) -> bool:
        if pos + HEADER.size + CHUNK_HEAD.size + 8 > end:
            return False
        opcode, length = HEADER.unpack_from(self.buf, pos)
        if length > MAX_RECORD or pos + HEADER.size + length > end:
            return False
        return opcode in (Opcode.CHUNK, Opcode.METADATA) and self._well_formed(opcode, pos, length)


def inner_records(data: bytes, offset: int, name: str, damage: list[Damage]) -> Iterator[tuple[int, bytes]]:
    """(opcode, body) of each record inside a chunk's decompressed ``data``; a record that does not fit is damage
    (the rest of the chunk is skipped)."""
    pos, end = 0, len(data)
    while pos < end:
        if pos + HEADER.size > end:
            damage.append(Damage(name, offset, "a record cut short inside a chunk: the rest of it skipped"))
            return
        opcode, length = HEADER.unpack_from(data, pos)
        body, pos = pos + HEADER.size, pos + HEADER.size + length
        if pos > end:
            damage.append(Damage(name, offset, "a record longer than its chunk: the rest of it skipped"))
            return
        yield opcode, data[body:pos]


def message_fields(body: bytes) -> tuple[int, int, int, bytes] | None:
    """(channel id, log time, publish time, data) of a message record's body; ``None`` if it is too short."""
    if len(body) < MESSAGE_HEAD.size:
        return None
    channel_id, _, log_time, publish_time = MESSAGE_HEAD.unpack_from(body)
    return channel_id, log_time, publish_time, body[MESSAGE_HEAD.size :]
