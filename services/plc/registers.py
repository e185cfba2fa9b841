"""The PLC register map as data (``docs/plc.md``): addresses, types, scaling, limits and bits, in one table.

The PC writes holding registers and reads input registers. The default map can be replaced by a JSON file for a
real PLC with another layout (``load_map``); every map is validated on load. Encoding and decoding are pure.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

from schemas.vehicle import PAPER_TRUCK, VehicleProfile

Table = Literal["holding", "input"]
RegisterType = Literal["u16", "i16", "i32"]
WIDTH = {"u16": 1, "i16": 1, "i32": 2}
RANGE = {"u16": (0, 65535), "i16": (-32768, 32767), "i32": (-(2**31), 2**31 - 1)}
"""Raw counts each type holds."""
REQUIRED_FIELDS: dict[str, Table] = {
    "control": "holding",
    "speed_setpoint": "holding",
    "steer_setpoint": "holding",
    "heartbeat": "holding",
    "status": "input",
    "speed": "input",
    "steer": "input",
    "heartbeat_echo": "input",
    "odometer": "input",
}
OPTIONAL_FIELDS: dict[str, Table] = {"battery": "input"}
"""Registers a PLC may have: ``battery``, the state of charge in percent (the state a fleet manager shows)."""
REQUIRED_BITS: dict[str, tuple[str, ...]] = {
    "control": ("enable", "fault_reset", "estop"),
    "status": ("ready", "enabled", "watchdog_tripped", "estop", "drive_fault", "steer_fault"),
}


class RegisterMapError(ValueError):
    """A register map that cannot be used; the message says what is wrong."""


@dataclass(frozen=True)
class Register:
    """One value: ``scale`` register counts per SI unit (1000 for mm/s from m/s); ``limit`` bounds |SI value|."""

    name: str
    table: Table
    address: int
    type: RegisterType = "u16"
    scale: float = 1.0
    unit: str = ""
    limit: float | None = None


@dataclass(frozen=True)
class Bit:
    name: str
    word: str
    bit: int


@dataclass(frozen=True)
class RegisterMap:
    registers: tuple[Register, ...]
    bits: tuple[Bit, ...]
    device_id: int = 1
    word_order: Literal["big", "little"] = "big"
    """Order of the two registers of an i32: ``big`` = high word first (the Modbus convention)."""

    def __post_init__(self) -> None:
        self.validate()

    # -- validation --------------------------------------------------------------------------------------------
    def validate(self) -> None:
        if not 1 <= self.device_id <= 247:
            raise RegisterMapError(f"device_id must be 1–247, got {self.device_id}")
        names = [r.name for r in self.registers]
        if len(names) != len(set(names)):
            raise RegisterMapError("register names must be unique")
        for name, table in REQUIRED_FIELDS.items():
            reg = self.get(name)
            if reg is None:
                raise RegisterMapError(f"the map has no {name!r} register")
            if reg.table != table:
                raise RegisterMapError(f"{name!r} must be a {table} register, not {reg.table}")
        for name, table in OPTIONAL_FIELDS.items():
            reg = self.get(name)
            if reg is not None and reg.table != table:
                raise RegisterMapError(f"{name!r} must be a {table} register, not {reg.table}")
        for table in ("holding", "input"):
            used: dict[int, str] = {}
            for reg in self.registers:
                if reg.table != table:
                    continue
                if reg.type not in WIDTH:
                    raise RegisterMapError(f"{reg.name}: unknown type {reg.type!r}")
                if not (reg.address >= 0 and reg.address + WIDTH[reg.type] <= 65536):
                    raise RegisterMapError(f"{reg.name}: address {reg.address} out of range")
                if not (math.isfinite(reg.scale) and reg.scale > 0):
                    raise RegisterMapError(f"{reg.name}: scale must be finite and > 0")
                for addr in range(reg.address, reg.address + WIDTH[reg.type]):
                    if addr in used:
                        raise RegisterMapError(f"{reg.name} overlaps {used[addr]} at {table} register {addr}")
                    used[addr] = reg.name
        for word, required in REQUIRED_BITS.items():
            present = {b.name for b in self.bits if b.word == word}
            if missing := set(required) - present:
                raise RegisterMapError(f"{word} lacks bits {sorted(missing)}")
        for b in self.bits:
            if self.get(b.word) is None or not 0 <= b.bit <= 15:
                raise RegisterMapError(f"bit {b.name}: no word {b.word!r} or bit {b.bit} outside 0–15")

    # -- lookups (indexed once: encode and decode run on every exchange) ------------------------------------------
    @cached_property
    def _by_name(self) -> dict[str, Register]:
        return {r.name: r for r in self.registers}

    @cached_property
    def _spans(self) -> dict[str, tuple[int, int]]:
        spans = {}
        for table in ("holding", "input"):
            regs = [r for r in self.registers if r.table == table]
            if regs:
                first = min(r.address for r in regs)
                spans[table] = (first, max(r.address + WIDTH[r.type] for r in regs) - first)
        return spans

    @cached_property
    def _bit_index(self) -> dict[tuple[str, str], int]:
        return {(b.word, b.name): b.bit for b in self.bits}

    def get(self, name: str) -> Register | None:
        return self._by_name.get(name)

    def __getitem__(self, name: str) -> Register:
        reg = self.get(name)
        if reg is None:
            raise KeyError(name)
        return reg

    def span(self, table: Table) -> tuple[int, int]:
        """(first address, count) covering every register of a table: one block read or write."""
        try:
            return self._spans[table]
        except KeyError:
            raise ValueError(f"the map has no {table} registers") from None

    def bit(self, word: str, name: str) -> int:
        try:
            return self._bit_index[(word, name)]
        except KeyError:
            raise KeyError(f"{word}.{name}") from None

    # -- encoding ----------------------------------------------------------------------------------------------
    def to_counts(self, name: str, value: float) -> tuple[int, bool]:
        """SI value → raw register value (two's complement for signed), clamped to the limit and the type.

        Returns (raw, limited): ``limited`` is True when the value was clamped. Non-finite values raise.
        """
        reg = self[name]
        if not math.isfinite(value):
            raise ValueError(f"{name}: refusing non-finite value {value!r}")
        limited = False
        if reg.limit is not None and abs(value) > reg.limit:
            value, limited = math.copysign(reg.limit, value), True
        counts = round(value * reg.scale)
        low, high = RANGE[reg.type]
        if not low <= counts <= high:
            counts, limited = max(low, min(high, counts)), True
        return counts & (0xFFFF if reg.type != "i32" else 0xFFFFFFFF), limited

    def from_counts(self, name: str, raw: int) -> float:
        reg = self[name]
        if reg.type == "i16" and raw >= 0x8000:
            raw -= 0x10000
        elif reg.type == "i32" and raw >= 0x80000000:
            raw -= 0x100000000
        return raw / reg.scale

    def encode(self, table: Table, values: dict[str, float]) -> tuple[list[int], list[str]]:
        """The register block of ``table`` (see ``span``) with ``values`` in SI units; unnamed registers are 0.

        Returns the registers and the names of values that were clamped.
        """
        first, count = self.span(table)
        block = [0] * count
        limited = []
        for name, value in values.items():
            reg = self[name]
            if reg.table != table:
                raise RegisterMapError(f"{name} is not a {table} register")
            raw, clamped = self.to_counts(name, value)
            if clamped:
                limited.append(name)
            offset = reg.address - first
            if WIDTH[reg.type] == 1:
                block[offset] = raw
            else:
                high, low = raw >> 16, raw & 0xFFFF
                block[offset : offset + 2] = [high, low] if self.word_order == "big" else [low, high]
        return block, limited

    def decode(self, table: Table, block: list[int]) -> dict[str, float]:
        """Every register of ``table`` from its block, in SI units (words as raw integers)."""
        first, count = self.span(table)
        if len(block) != count:
            raise RegisterMapError(f"{table} block has {len(block)} registers, expected {count}")
        out: dict[str, float] = {}
        for reg in self.registers:
            if reg.table != table:
                continue
            offset = reg.address - first
            if WIDTH[reg.type] == 1:
                raw = block[offset]
            else:
                a, b = block[offset], block[offset + 1]
                raw = (a << 16 | b) if self.word_order == "big" else (b << 16 | a)
            out[reg.name] = self.from_counts(reg.name, raw)
        return out

    def pack_bits(self, word: str, flags: dict[str, bool]) -> int:
        value = 0
        for name, on in flags.items():
            if on:
                value |= 1 << self.bit(word, name)
        return value

    def unpack_bits(self, word: str, value: int) -> dict[str, bool]:
        return {b.name: bool(int(value) >> b.bit & 1) for b in self.bits if b.word == word}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _registers(*rows: tuple[Any, ...]) -> tuple[Register, ...]:
    return tuple(Register(*row) for row in rows)


DEFAULT_MAP = RegisterMap(
    registers=_registers(
        # name, table, address, type, scale, unit, limit
        ("control", "holding", 0, "u16"),
        ("speed_setpoint", "holding", 1, "i16", 1000.0, "mm/s", PAPER_TRUCK.drive.v_max),
        ("steer_setpoint", "holding", 2, "i16", 1000.0, "mrad", PAPER_TRUCK.steering.delta_max),
        ("heartbeat", "holding", 3, "u16"),
        ("status", "input", 0, "u16"),
        ("speed", "input", 1, "i16", 1000.0, "mm/s"),
        ("steer", "input", 2, "i16", 1000.0, "mrad"),
        ("heartbeat_echo", "input", 3, "u16"),
        ("odometer", "input", 4, "i32", 1000.0, "mm"),
        ("battery", "input", 6, "u16", 10.0, "0.1 %", 100.0),
    ),
    bits=tuple(
        Bit(name, word, bit)
        for word, names in (
            ("control", ("enable", "fault_reset", "estop")),
            (
                "status",
                (
                    "ready",
                    "enabled",
                    "watchdog_tripped",
                    "estop",
                    "drive_fault",
                    "steer_fault",
                    "setpoint_limited",
                    "field_violated",
                ),
            ),
        )
        for bit, name in enumerate(names)
    ),
)
"""The default layout (``docs/plc.md``), plus status bit 6 ``setpoint_limited`` (a setpoint beyond the PLC's limits
was clamped) and bit 7 ``field_violated`` (the safety laser scanner's protective field: the PLC holds the drive at
zero while it is set, whatever the command). The setpoint limits are the paper truck's: the map never admits more
than the truck may do."""


def load_map(path: Path) -> RegisterMap:
    """A register map from JSON: ``{"device_id", "word_order", "registers": [...], "bits": [...]}``."""
    try:
        return map_from_dict(json.loads(path.read_text()))
    except (OSError, ValueError) as error:
        raise RegisterMapError(f"{path}: {error}") from error


def map_from_dict(data: Any) -> RegisterMap:
    """A register map from its JSON object (as ``RegisterMap.to_dict`` writes it); ``RegisterMapError`` else."""
    try:
        return RegisterMap(
            registers=tuple(Register(**row) for row in data["registers"]),
            bits=tuple(Bit(**row) for row in data["bits"]),
            device_id=data.get("device_id", 1),
            word_order=data.get("word_order", "big"),
        )
    except RegisterMapError:
        raise
    except (ValueError, KeyError, TypeError, AttributeError) as error:
        raise RegisterMapError(f"register map: {error!r}") from error


def map_for(profile: VehicleProfile) -> RegisterMap:
    """The truck's register map: the profile's own, or the default layout with the profile's setpoint limits."""
    if profile.register_map is not None:
        return map_from_dict(profile.register_map)
    limits = {"speed_setpoint": profile.drive.v_max, "steer_setpoint": profile.steering.delta_max}
    registers = tuple(replace(r, limit=limits.get(r.name, r.limit)) for r in DEFAULT_MAP.registers)
    return replace(DEFAULT_MAP, registers=registers)


@dataclass(frozen=True)
class Setpoints:
    """What the PC writes each cycle, in SI units."""

    enable: bool = False
    fault_reset: bool = False
    estop: bool = False
    speed: float = 0.0
    steer: float = 0.0
    heartbeat: int = 0

    def encode(self, register_map: RegisterMap) -> tuple[list[int], list[str]]:
        control = register_map.pack_bits(
            "control", {"enable": self.enable, "fault_reset": self.fault_reset, "estop": self.estop}
        )
        return register_map.encode(
            "holding",
            {
                "control": control,
                "speed_setpoint": self.speed,
                "steer_setpoint": self.steer,
                "heartbeat": self.heartbeat % 65536,
            },
        )


@dataclass(frozen=True)
class Feedback:
    """What the PC reads each cycle, in SI units."""

    status: dict[str, bool] = field(default_factory=dict)
    speed: float = 0.0
    steer: float = 0.0
    heartbeat_echo: int = 0
    odometer: float = 0.0
    battery: float | None = None
    """State of charge, percent; ``None`` where the map has no ``battery`` register."""

    @classmethod
    def decode(cls, register_map: RegisterMap, block: list[int]) -> Feedback:
        values = register_map.decode("input", block)
        return cls(
            status=register_map.unpack_bits("status", int(values["status"])),
            speed=values["speed"],
            steer=values["steer"],
            heartbeat_echo=int(values["heartbeat_echo"]),
            odometer=values["odometer"],
            battery=values.get("battery"),
        )

    def encode(self, register_map: RegisterMap) -> list[int]:
        status = register_map.pack_bits("status", self.status)
        block, _ = register_map.encode(
            "input",
            {
                "status": status,
                "speed": self.speed,
                "steer": self.steer,
                "heartbeat_echo": self.heartbeat_echo,
                "odometer": self.odometer,
                **({"battery": self.battery} if self.battery is not None and register_map.get("battery") else {}),
            },
        )
        return block
