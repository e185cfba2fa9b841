"""NAV200 telegram codec: pure functions, no I/O.

Frame (both directions)::

    +------+-----+------+------+-----------------+-----+
    | STX  | LEN | MODE | FUNC | data (LEN − 5)  | BCC |
    | 0x02 | u8  | 'P'  | 'P'  | little-endian   | u8  |
    +------+-----+------+------+-----------------+-----+

LEN counts the whole telegram; BCC is the XOR of every byte before it, so the XOR of a whole telegram is 0.
There is no end byte and no escaping, so 0x02 may appear in the data and as the BCC: the decoder frames by
STX → LEN → BCC and, on a bad header or BCC, drops the one STX byte and searches for the next one.

Units are converted at the edge: metres, radians and m/s inside the project; mm, binary angles and mm/s on
the wire.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from enum import StrEnum
from functools import reduce
from typing import Any

from services.localisation.nav200.tables import (
    ANGLE_COUNTS,
    ERROR_DATA_LENGTH,
    ERROR_FORMAT,
    ERROR_FUNCTION,
    MAX_LENGTH,
    MIN_LENGTH,
    REPLY_FORMATS,
    REQUEST_FORMATS,
    STX,
)

FormatTable = dict[tuple[str, str], str | None]


class Nav200Error(IOError):
    """Base of every NAV200 error."""


class TelegramError(Nav200Error, ValueError):
    """A telegram that cannot be encoded or parsed."""


def bcc(data: bytes | bytearray | memoryview) -> int:
    """XOR of all bytes."""
    return reduce(lambda a, b: a ^ b, bytes(data), 0)


@dataclass(frozen=True)
class Telegram:
    """One telegram: mode letter, function letter and the raw data bytes."""

    mode: str
    function: str
    data: bytes = b""

    def __post_init__(self) -> None:
        for name in ("mode", "function"):
            value = getattr(self, name)
            if len(value) != 1 or not value.isascii():
                raise TelegramError(f"{name} must be one ASCII letter, got {value!r}")
        if len(self.data) > MAX_LENGTH - MIN_LENGTH:
            raise TelegramError(f"data of {len(self.data)} bytes does not fit a telegram (max 250)")

    @property
    def key(self) -> tuple[str, str]:
        return self.mode, self.function

    def encode(self) -> bytes:
        """The telegram on the wire, BCC included."""
        body = bytes([STX, MIN_LENGTH + len(self.data)]) + self.mode.encode() + self.function.encode() + self.data
        return body + bytes([bcc(body)])


def _letter(byte: int) -> bool:
    return 0x41 <= byte <= 0x5A or 0x61 <= byte <= 0x7A


def _data_length_ok(table: FormatTable, mode: str, function: str, data_length: int) -> bool:
    if function == ERROR_FUNCTION:
        return data_length == ERROR_DATA_LENGTH
    if (mode, function) not in table:
        return False
    fmt = table[(mode, function)]
    return fmt is None or struct.calcsize(fmt) == data_length


@dataclass(frozen=True)
class DecodeResult:
    """What one call of ``decode`` found."""

    consumed: int
    """Bytes at the head of the buffer that are done with (skipped garbage and the telegram)."""
    telegram: Telegram | None
    skipped: int = 0
    """Bytes dropped as garbage."""
    bad_bcc: int = 0
    bad_header: int = 0


def decode(buffer: bytes | bytearray, table: FormatTable | None = None) -> DecodeResult:
    """Find the first telegram in ``buffer``.

    ``table`` (``REPLY_FORMATS`` or ``REQUEST_FORMATS``) also checks that mode, function and length are a known
    telegram, which makes false accepts in line noise vanishingly rare; without it any letters are accepted
    (an emulator must see unknown commands to answer them). Returns ``telegram=None`` when no complete telegram
    is there yet; the bytes from ``consumed`` on must be kept for the next call.
    """
    start, bad_bcc, bad_header = 0, 0, 0
    size = len(buffer)
    while True:
        head = buffer.find(STX, start)
        if head < 0:
            return DecodeResult(size, None, size, bad_bcc, bad_header)
        if size - head < 2:
            return DecodeResult(head, None, head, bad_bcc, bad_header)
        length = buffer[head + 1]
        header_bad = length < MIN_LENGTH
        if not header_bad and size - head >= 4:
            mode, function = buffer[head + 2], buffer[head + 3]
            header_bad = not (_letter(mode) and _letter(function))
            if not header_bad and table is not None:
                header_bad = not _data_length_ok(table, chr(mode), chr(function), length - MIN_LENGTH)
        if header_bad:
            bad_header += 1
            start = head + 1
            continue
        if size - head < length:
            return DecodeResult(head, None, head, bad_bcc, bad_header)
        frame = bytes(buffer[head : head + length])
        if bcc(frame) != 0:
            bad_bcc += 1
            start = head + 1
            continue
        telegram = Telegram(chr(frame[2]), chr(frame[3]), frame[4:-1])
        return DecodeResult(head + length, telegram, head, bad_bcc, bad_header)


@dataclass
class DecoderStats:
    telegrams: int = 0
    skipped_bytes: int = 0
    bad_bcc: int = 0
    bad_header: int = 0


@dataclass
class StreamDecoder:
    """Incremental decoder over a byte stream: ``feed`` bytes in any pieces, get whole telegrams out."""

    table: FormatTable | None = None
    stats: DecoderStats = field(default_factory=DecoderStats)
    _buffer: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes | bytearray = b"") -> list[Telegram]:
        self._buffer.extend(data)
        found: list[Telegram] = []
        while True:
            result = decode(self._buffer, self.table)
            self.stats.skipped_bytes += result.skipped
            self.stats.bad_bcc += result.bad_bcc
            self.stats.bad_header += result.bad_header
            del self._buffer[: result.consumed]
            if result.telegram is None:
                return found
            self.stats.telegrams += 1
            found.append(result.telegram)

    @property
    def pending(self) -> int:
        """Bytes kept back as the start of an incomplete telegram."""
        return len(self._buffer)

    def give_up_partial(self) -> list[Telegram]:
        """Drop the head of a pending partial telegram (after a timeout) and rescan what follows it."""
        if not self._buffer:
            return []
        del self._buffer[:1]
        self.stats.skipped_bytes += 1
        return self.feed()

    def clear(self) -> None:
        self.stats.skipped_bytes += len(self._buffer)
        self._buffer.clear()


# ---------------------------------------------------------------------------------------------------- packing


def pack(mode: str, function: str, *values: Any, table: FormatTable = REQUEST_FORMATS) -> Telegram:
    """A telegram whose data is ``values`` packed by the table's format for (mode, function)."""
    key = (mode, function)
    if function == ERROR_FUNCTION:
        fmt: str | None = ERROR_FORMAT
    elif key in table:
        fmt = table[key]
    else:
        raise TelegramError(f"unknown telegram {mode}{function}")
    if fmt is None:
        (text,) = values
        return Telegram(mode, function, str(text).encode("latin-1"))
    try:
        return Telegram(mode, function, struct.pack(fmt, *values))
    except struct.error as error:
        raise TelegramError(f"{mode}{function}: cannot pack {values!r}: {error}") from None


def unpack(telegram: Telegram, table: FormatTable = REPLY_FORMATS) -> tuple[Any, ...]:
    """The data fields of a telegram, by the table's format."""
    if telegram.function == ERROR_FUNCTION:
        fmt: str | None = ERROR_FORMAT
    elif telegram.key in table:
        fmt = table[telegram.key]
    else:
        raise TelegramError(f"unknown telegram {telegram.mode}{telegram.function}")
    if fmt is None:
        return (telegram.data.decode("latin-1"),)
    if struct.calcsize(fmt) != len(telegram.data):
        raise TelegramError(
            f"{telegram.mode}{telegram.function} has {len(telegram.data)} data bytes, expected {struct.calcsize(fmt)}"
        )
    return struct.unpack(fmt, telegram.data)


# ------------------------------------------------------------------------------------------------------ units


class OmegaScale(StrEnum):
    """*open*: the angular-rate unit of ``PV``/``Pw``."""

    BINARY = "binary"
    """65536 counts = 360°/s."""
    HALF_DEGREE = "half-degree"
    """1 count = 0.5°/s."""


def metres_to_mm(value: float) -> int:
    return round(value * 1000.0)


def mm_to_metres(value: int) -> float:
    return value / 1000.0


def angle_to_counts(angle: float) -> int:
    """Radians → unsigned 16-bit binary angle."""
    return round(angle / (2.0 * math.pi) * ANGLE_COUNTS) % ANGLE_COUNTS


def counts_to_angle(counts: int) -> float:
    """Binary angle (read unsigned or signed, the same angle) → radians in (−π, π]."""
    angle = (counts % ANGLE_COUNTS) * 2.0 * math.pi / ANGLE_COUNTS
    return angle - 2.0 * math.pi if angle > math.pi else angle


def _i16(value: float) -> int:
    return max(-32768, min(32767, round(value)))


def speed_to_wire(speed: float) -> int:
    """m/s → i16 mm/s (clamped)."""
    return _i16(speed * 1000.0)


def omega_to_wire(omega: float, scale: OmegaScale) -> int:
    if scale is OmegaScale.BINARY:
        return _i16(omega / (2.0 * math.pi) * ANGLE_COUNTS)
    return _i16(math.degrees(omega) / 0.5)


def omega_from_wire(counts: int, scale: OmegaScale) -> float:
    if scale is OmegaScale.BINARY:
        return counts * 2.0 * math.pi / ANGLE_COUNTS
    return math.radians(counts * 0.5)
