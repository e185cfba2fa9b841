"""NAV200 telegrams in project units: typed views of replies, request builders and ``describe`` (for
``forkfleet nav200 decode``). Framing and packing are in ``codec``."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

from services.localisation.nav200.codec import (
    OmegaScale,
    Telegram,
    TelegramError,
    angle_to_counts,
    counts_to_angle,
    metres_to_mm,
    mm_to_metres,
    omega_from_wire,
    omega_to_wire,
    pack,
    speed_to_wire,
    unpack,
)
from services.localisation.nav200.tables import (
    END_OF_LIST,
    ERROR_CLASSES,
    ERROR_CODES,
    ERROR_DATA_LENGTH,
    ERROR_FUNCTION,
    ERROR_GROUPS,
    NO_POSITION_CODES,
    REPLY_FORMATS,
    REQUEST_FORMATS,
    REQUEST_NAMES,
)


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
