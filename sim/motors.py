"""Drive and steering motors behind the PLC's 10 ms loop (section 4.2), with a real truck's limits.

Each PLC cycle:

- drive: the setpoint is zero inside the deadband (a command too small to break the truck away), a PI speed
  loop gives an acceleration demand, limited to ``drive_accel`` when speeding up and ``drive_decel`` when
  slowing down, and the speed is clamped to ``drive_speed_max``;
- steering: the setpoint is clamped to the stop ``steer_max``; a proportional position loop gives a rate
  demand, limited to ``steer_rate`` and to the speed from which the motor can stop at ``steer_accel`` before
  the target; the rate may change by at most ``steer_accel`` per second.

Default limits are those of an electric counterbalance or reach truck in automatic mode: 0.5 m/s² acceleration
and 1.0 m/s² service braking (so 0.5 m from 1 m/s), a steering motor of 1.2 rad/s (≈ 70°/s) and 6 rad/s²,
an 85° steering stop (1.48 rad), a 5 mm/s drive deadband. Works on floats (``math``) and numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.common.numeric import Real, backend


@dataclass(frozen=True)
class MotorLimits:
    cycle: float = 0.01
    """PLC cycle, s."""
    drive_accel: float = PAPER_TRUCK.drive.accel
    drive_decel: float = PAPER_TRUCK.drive.braking
    drive_speed_max: float = PAPER_TRUCK.drive.top_speed
    drive_deadband: float = PAPER_TRUCK.drive.deadband
    drive_kp: float = 8.0
    drive_ki: float = 2.0
    steer_rate: float = PAPER_TRUCK.steering.rate
    steer_accel: float = PAPER_TRUCK.steering.accel
    steer_max: float = PAPER_TRUCK.steering.delta_max
    steer_kp: float = 15.0

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"motor limit {name} must be finite and >= 0, got {value!r}")
        if self.cycle <= 0:
            raise ValueError("cycle must be > 0")

    @classmethod
    def for_profile(cls, profile: VehicleProfile, cycle: float = 0.01) -> MotorLimits:
        """The motors of the truck a profile describes (the PI gains are the emulator's own)."""
        return cls(
            cycle=cycle,
            drive_accel=profile.drive.accel,
            drive_decel=profile.drive.braking,
            drive_speed_max=profile.drive.top_speed,
            drive_deadband=profile.drive.deadband,
            steer_rate=profile.steering.rate,
            steer_accel=profile.steering.accel,
            steer_max=profile.steering.delta_max,
        )

    def stopping_distance(self, speed: float) -> float:
        """Distance to standstill from ``speed`` at the service deceleration, m."""
        return speed * speed / (2.0 * self.drive_decel) if self.drive_decel > 0 else float("inf")


@dataclass(frozen=True)
class MotorState:
    v: Real = 0.0
    """Drive wheel speed, m/s."""
    v_integral: Real = 0.0
    delta: Real = 0.0
    """Steering angle, rad."""
    delta_rate: Real = 0.0


def motors_step(state: MotorState, v_setpoint: Real, delta_setpoint: Real, limits: MotorLimits) -> MotorState:
    """One PLC cycle of both motor loops."""
    dt = limits.cycle
    xp = backend(state.v, state.v_integral, state.delta, state.delta_rate, v_setpoint, delta_setpoint)
    target = xp.where(xp.abs(v_setpoint) < limits.drive_deadband, 0.0, v_setpoint)
    target = xp.clip(target, -limits.drive_speed_max, limits.drive_speed_max)
    error = target - state.v
    demand = limits.drive_kp * error + limits.drive_ki * state.v_integral
    speeding_up = demand * state.v >= 0.0
    accel_cap = xp.where(speeding_up, limits.drive_accel, limits.drive_decel)
    accel = xp.clip(demand, -accel_cap, accel_cap)
    saturated = xp.abs(demand) > accel_cap
    stop_asked = target == 0.0
    v_integral = xp.where(
        saturated | stop_asked,
        xp.where(stop_asked, 0.0, state.v_integral),
        state.v_integral + error * dt,
    )
    v = xp.clip(state.v + accel * dt, -limits.drive_speed_max, limits.drive_speed_max)
    # At a stop request the brake holds the truck instead of letting the loop oscillate around zero.
    v = xp.where(stop_asked & (xp.abs(state.v) <= limits.drive_decel * dt), 0.0, v)

    error_delta = xp.clip(delta_setpoint, -limits.steer_max, limits.steer_max) - state.delta
    # Proportional demand, capped by the rate limit and by the speed from which the motor can still stop
    # at its acceleration limit before the target (no overshoot into the end stop).
    a_dt = limits.steer_accel * dt
    reachable = 0.5 * (xp.sqrt(a_dt * a_dt + 8.0 * limits.steer_accel * xp.abs(error_delta)) - a_dt)
    rate_demand = xp.sign(error_delta) * xp.minimum(
        xp.minimum(limits.steer_kp * xp.abs(error_delta), limits.steer_rate), reachable
    )
    max_change = limits.steer_accel * dt
    rate = xp.clip(rate_demand, state.delta_rate - max_change, state.delta_rate + max_change)
    delta = xp.clip(state.delta + rate * dt, -limits.steer_max, limits.steer_max)
    at_stop = ((delta >= limits.steer_max) & (rate > 0)) | ((delta <= -limits.steer_max) & (rate < 0))
    rate = xp.where(at_stop, 0.0, rate)
    return MotorState(v=v, v_integral=v_integral, delta=delta, delta_rate=rate)
