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
    END_OF_LIST,
    ERROR_CLASSES,
    ERROR_CODES,
    ERROR_DATA_LENGTH,
    ERROR_FORMAT,
    ERROR_FUNCTION,
    ERROR_GROUPS,
    MAX_LENGTH,
    MIN_LENGTH,
    NO_POSITION_CODES,
    REPLY_FORMATS,
    REQUEST_FORMATS,
    REQUEST_NAMES,
    STX,
)

FormatTable = dict[tuple[str, str], str | None]


class Nav200Error(IOError):
    """Base of every NAV200 error."""


class TelegramError(Nav200Error, ValueError):
    """A telegram that cannot be encoded or parsed."""


class ChecksumError(TelegramError):
    def __init__(self, expected: int, actual: int) -> None:
        super().__init__(f"bad BCC: expected 0x{expected:02X}, got 0x{actual:02X}")
        self.expected = expected
        self.actual = actual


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


# ------------------------------------------------------------------------------------------------ typed views


@dataclass(frozen=True)
class Position:
    """A ``PP`` reply in project units."""

    x: float
    y: float
    theta: float
    quality: int
    reflectors: int

    @property
    def has_fix(self) -> bool:
        """False for the "no valid position" quality codes."""
        return self.quality not in NO_POSITION_CODES


@dataclass(frozen=True)
class ErrorReply:
    mode: str
    failed_function: str
    error_class: int
    error_group: int
    error_code: int

    @property
    def text(self) -> str:
        return (
            f"{ERROR_CLASSES.get(self.error_class, f'class {self.error_class}')} / "
            f"{ERROR_GROUPS.get(self.error_group, f'group {self.error_group}')}: "
            f"{ERROR_CODES.get(self.error_code, f'code {self.error_code}')}"
        )


@dataclass(frozen=True)
class Reflector:
    layer: int
    number: int
    x: float
    y: float


def position_reply(x: float, y: float, theta: float, quality: int, reflectors: int) -> Telegram:
    return pack(
        "P", "P", metres_to_mm(x), metres_to_mm(y), angle_to_counts(theta), quality, reflectors, table=REPLY_FORMATS
    )


def parse_position(telegram: Telegram) -> Position:
    x, y, theta, quality, reflectors = unpack(telegram)
    return Position(mm_to_metres(x), mm_to_metres(y), counts_to_angle(theta), quality, reflectors)


def error_reply(mode: str, failed_function: str, error_class: int, group: int, code: int) -> Telegram:
    return pack(mode, ERROR_FUNCTION, failed_function.encode("latin-1")[:1], error_class, group, code)


def parse_error(telegram: Telegram) -> ErrorReply:
    f0, f1, f2, f3 = unpack(telegram)
    return ErrorReply(telegram.mode, f0.decode("latin-1"), f1, f2, f3)


def parse_reflector(telegram: Telegram) -> Reflector:
    layer, number, x, y = unpack(telegram)
    return Reflector(layer, number, mm_to_metres(x), mm_to_metres(y))


def position_request(
    speed: tuple[float, float, float] | None = None, frame: str = "map", omega_scale: OmegaScale = OmegaScale.BINARY
) -> Telegram:
    """``PP``, or ``PV`` (speed in the map frame) / ``Pw`` (vehicle frame) with (vx, vy, ω) fed to the sensor."""
    if speed is None:
        return pack("P", "P")
    vx, vy, omega = speed
    function = "V" if frame == "map" else "w"
    return pack("P", function, speed_to_wire(vx), speed_to_wire(vy), omega_to_wire(omega, omega_scale))


def describe(telegram: Telegram, omega_scale: OmegaScale = OmegaScale.BINARY) -> dict[str, Any]:
    """A JSON-ready description: ``mode``, ``function``, ``kind`` and the fields in project units."""
    out: dict[str, Any] = {"mode": telegram.mode, "function": telegram.function}
    key = telegram.key
    if telegram.function == ERROR_FUNCTION and len(telegram.data) == ERROR_DATA_LENGTH:
        err = parse_error(telegram)
        return out | {
            "kind": "error",
            "failed_function": err.failed_function,
            "error_class": err.error_class,
            "error_group": err.error_group,
            "error_code": err.error_code,
            "text": err.text,
        }
    reply_fmt = REPLY_FORMATS.get(key, "?")
    if key in REPLY_FORMATS and (reply_fmt is None or struct.calcsize(reply_fmt) == len(telegram.data)):
        return out | _describe_reply(telegram)
    if key in REQUEST_FORMATS:
        return out | {"kind": "request", "name": REQUEST_NAMES[key]} | _describe_request(telegram, omega_scale)
    raise TelegramError(f"unknown telegram {telegram.mode}{telegram.function} with {len(telegram.data)} data bytes")


def _describe_reply(telegram: Telegram) -> dict[str, Any]:
    function = telegram.function
    values = unpack(telegram)
    mode = telegram.mode
    if function == "A" or (mode, function) == ("S", "A"):
        return {"kind": "ack"}
    if (mode, function) == ("P", "P"):
        pos = parse_position(telegram)
        return {
            "kind": "position",
            "x": pos.x,
            "y": pos.y,
            "theta": pos.theta,
            "quality": pos.quality,
            "reflectors": pos.reflectors,
            "has_fix": pos.has_fix,
        }
    if (function == "R" and mode in "SMU") or (mode, function) in {("S", "C"), ("S", "I"), ("S", "D")}:
        ref = parse_reflector(telegram)
        out: dict[str, Any] = {"kind": "reflector", "layer": ref.layer, "number": ref.number, "x": ref.x, "y": ref.y}
        if mode == "U":
            out["end_of_list"] = ref.number == END_OF_LIST
        return out
    simple: dict[tuple[str, str], tuple[str, tuple[str, ...]]] = {
        ("S", "V"): ("version", ("version",)),
        ("S", "T"): ("version_text", ("text",)),
        ("S", "S"): ("serial_number", ("serial_number",)),
        ("R", "G"): ("radius", ("layer", "radius")),
        ("P", "L"): ("layer", ("layer",)),
        ("P", "C"): ("nearest", ("count",)),
        ("M", "S"): ("mapping", ("layer", "count")),
        ("D", "R"): ("download", ("layer", "number")),
    }
    if (mode, function) in simple:
        kind, names = simple[(mode, function)]
        fields = dict(zip(names, values, strict=True))
        if kind == "version":
            fields["version"] = fields["version"].hex()
        return {"kind": kind, **fields}
    if (mode, function) == ("P", "M"):
        layer, x, y, theta = values
        return {
            "kind": "seed",
            "layer": layer,
            "x": mm_to_metres(x),
            "y": mm_to_metres(y),
            "theta": counts_to_angle(theta),
        }
    if (mode, function) == ("P", "O"):
        r_min, r_max = values
        return {"kind": "radii", "r_min": mm_to_metres(r_min), "r_max": mm_to_metres(r_max)}
    return {"kind": "reply", "values": list(values)}  # pragma: no cover - every reply format is handled above


def _describe_request(telegram: Telegram, omega_scale: OmegaScale) -> dict[str, Any]:
    values = unpack(telegram, REQUEST_FORMATS)
    if telegram.key in {("P", "V"), ("P", "w")}:
        vx, vy, omega = values
        return {"vx": vx / 1000.0, "vy": vy / 1000.0, "omega": omega_from_wire(omega, omega_scale)}
    if telegram.key == ("P", "v"):
        vx, vy = values
        return {"vx": vx / 1000.0, "vy": vy / 1000.0}
    return {"values": list(values)} if values else {}
