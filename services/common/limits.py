"""The truck's drive and steering limits, the one clamp that every command passes (controller and plc), and the
fastest a drive within such limits covers a distance."""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas.vehicle import PAPER_TRUCK as PAPER_PROFILE
from services.common.numeric import Real, backend


@dataclass(frozen=True)
class DriveLimits:
    """Physical limits of the rear drive-and-steer wheel, SI units."""

    v_max: float
    """Drive speed, m/s, either direction."""
    delta_max: float
    """Steering angle, rad, either side (the steering stop)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.v_max) and 0.0 < self.v_max <= 10.0):
            raise ValueError(f"v_max must be within (0, 10] m/s, got {self.v_max!r}")
        if not (math.isfinite(self.delta_max) and 0.0 < self.delta_max < math.pi / 2):
            raise ValueError(f"delta_max must be within (0, pi/2) rad, got {self.delta_max!r}")

    def clamp(self, v: float, delta: float) -> tuple[float, float, bool]:
        """(v, δ) within the limits, and whether either had to be clamped. Non-finite values become 0."""
        limited = False
        if not math.isfinite(v):
            v, limited = 0.0, True
        if not math.isfinite(delta):
            delta, limited = 0.0, True
        if abs(v) > self.v_max:
            v, limited = math.copysign(self.v_max, v), True
        if abs(delta) > self.delta_max:
            delta, limited = math.copysign(self.delta_max, delta), True
        return v, delta, limited


PAPER_TRUCK = DriveLimits(v_max=PAPER_PROFILE.drive.v_max, delta_max=PAPER_PROFILE.steering.delta_max)
"""The limits of the default profile, the paper's truck: |v| ≤ 1 m/s, |δ| ≤ 1.48 rad."""


def rest_to_rest_time(path: Real, accel: float, brake: float, v_max: float) -> Real:
    """The bang–bang time to cover ``path`` m from rest to rest (floats or arrays), s: path / v_max + v_max / 2a +
    v_max / 2b once top speed is reached, else the triangular profile v_p / a + v_p / b, v_p = √(2 s a b / (a + b)).
    """
    xp = backend(path)
    reach = v_max**2 / (2 * accel) + v_max**2 / (2 * brake)
    cruise = path / v_max + v_max / (2 * accel) + v_max / (2 * brake)
    peak = xp.sqrt(2 * xp.maximum(path, 0.0) * accel * brake / (accel + brake))
    time: Real = xp.where(path >= reach, cruise, peak / accel + peak / brake)
    return time
