"""Settings of the NAV200 emulator: noise, faults, the protocol's open points, and the reflector world."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from services.localisation.nav200.codec import OmegaScale


def default_world() -> list[tuple[float, float]]:
    """Reflectors on the walls of a 30 m × 20 m hall centred on the origin, every 5 m."""
    points = [(x, y) for x in range(-15, 16, 5) for y in (-10, 10)]
    points += [(x, y) for x in (-15, 15) for y in (-5, 0, 5)]
    return [(float(x), float(y)) for x, y in points]


@dataclass
class EmulatorConfig:
    noise_position: float = 0.008
    """σ of the position noise, m (NAV200 datasheet: 8 mm)."""
    noise_heading: float = math.radians(0.1)
    latency: float = 0.0
    """Extra delay before each reply, s."""
    dropout: float = 0.0
    """Probability that a request gets no reply."""
    bad_bcc: float = 0.0
    """Probability that a reply is sent with a corrupted BCC."""
    error_rate: float = 0.0
    """Probability that a position request gets an error telegram."""
    low_quality_rate: float = 0.0
    """Low-quality spells started per second."""
    low_quality_duration: float = 1.0
    low_quality_value: int = 20
    omega_scale: OmegaScale = OmegaScale.BINARY
    error_mode_byte: Literal["request", "current"] = "request"
    stall_code: int = 0xFF
    scan_period: float = 0.125
    """The head turns at ≈ 8 Hz; a position is as old as the last scan unless speed is fed in."""
    power_up_mode: Literal["S", "P"] = "S"
    seed: int = 0
    version: bytes = b"\x01\x05\x00"
    version_text: str = "NAV200 emulator (forkfleet)"
    serial_number: int = 4242


@dataclass
class EmulatorCounters:
    requests: int = 0
    replies: int = 0
    dropped: int = 0
    corrupted: int = 0
    errors: int = 0
    injected_errors: int = 0
