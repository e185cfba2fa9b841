"""The PLC's 10 ms cycle: control word edges, communication watchdog, latching e-stop, setpoint limits and the
drive and steering motor loops of ``sim.motors``. Pure logic over an injected clock; the Modbus server and the
plant read and write it through ``write_holding`` / ``input_block`` / ``applied``.

Latching rules, as on a real truck:

- the watchdog trips when the heartbeat register has not changed for ``watchdog_timeout`` while enabled;
- the software e-stop bit trips at once;
- a trip drops the drive setpoint to zero (the motor ramps down at its braking limit) and disables the drive;
- a trip stays latched until a fault-reset edge with its cause gone, and the truck moves again only after a
  fresh enable edge following the reset.

With ``latching=False`` it is the other kind of PLC, the one the plc service must not trust: a fault clears as
soon as its cause is gone and the drive runs whenever ``enable`` is high, edge or not. (Faults of the wire, such as
replies held back, are ``sim.wire``'s.)
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from services.plc.registers import DEFAULT_MAP, Feedback, RegisterMap
from sim.motors import MotorLimits, MotorState, motors_step


@dataclass(frozen=True)
class PlcConfig:
    register_map: RegisterMap = DEFAULT_MAP
    watchdog_timeout: float = 0.25
    """s without a heartbeat change before the drive trips (5 of the plc service's 50 ms cycles)."""
    motors: MotorLimits = field(default_factory=MotorLimits)
    latching: bool = True
    battery_drain: float = 0.05
    """Percent of charge per metre driven (a full battery lasts 2 km); the simulated truck never charges."""

    @property
    def cycle(self) -> float:
        return self.motors.cycle


@dataclass
class PlcModel:
    config: PlcConfig = field(default_factory=PlcConfig)
    clock: Callable[[], float] = time.monotonic

    def __post_init__(self) -> None:
        first, count = self.config.register_map.span("holding")
        self._holding_first = first
        self.holding = [0] * count
        self.motor = MotorState()
        self.odometer = 0.0
        self.battery = 100.0
        self.enabled = False
        self.watchdog_tripped = False
        self.estop_latched = False
        self.drive_fault = False
        self.steer_fault = False
        self.setpoint_limited = False
        self.field_violated = False
        """The safety scanner's input (the simulator sets it): the drive is held at zero while it is set."""
        self.target_speed = 0.0
        self.target_steer = 0.0
        self.last_heartbeat_change = self.clock()
        self.trip_time: float | None = None
        self._previous_control: dict[str, bool] = {"enable": False, "fault_reset": False, "estop": False}
        self._reset_since_trip = True
        self._lock = threading.Lock()
        self.writes = 0

    # -- the Modbus side -------------------------------------------------------------------------------------
    def write_holding(self, address: int, values: list[int]) -> None:
        """Registers written by the PC (any subset of the holding block)."""
        with self._lock:
            rmap = self.config.register_map
            heartbeat_offset = rmap["heartbeat"].address - self._holding_first
            before = self.holding[heartbeat_offset]
            for i, value in enumerate(values):
                offset = address - self._holding_first + i
                if 0 <= offset < len(self.holding):
                    self.holding[offset] = int(value) & 0xFFFF
            if self.holding[heartbeat_offset] != before:
                self.last_heartbeat_change = self.clock()
            self.writes += 1

    def holding_block(self) -> list[int]:
        with self._lock:
            return list(self.holding)

    def input_block(self) -> list[int]:
        with self._lock:
            return self.feedback().encode(self.config.register_map)

    def feedback(self) -> Feedback:
        rmap = self.config.register_map
        heartbeat = int(rmap.decode("holding", self.holding)["heartbeat"])
        return Feedback(
            status={
                "ready": not (self.drive_fault or self.steer_fault),
                "enabled": self.enabled,
                "watchdog_tripped": self.watchdog_tripped,
                "estop": self.estop_latched,
                "drive_fault": self.drive_fault,
                "steer_fault": self.steer_fault,
                "setpoint_limited": self.setpoint_limited,
                "field_violated": self.field_violated,
            },
            speed=float(self.motor.v),
            steer=float(self.motor.delta),
            heartbeat_echo=heartbeat,
            odometer=self.odometer,
            battery=self.battery,
        )

    # -- the plant side --------------------------------------------------------------------------------------
    @property
    def applied(self) -> tuple[float, float]:
        """Drive speed and steering angle of the motors now, for the plant."""
        with self._lock:
            return float(self.motor.v), float(self.motor.delta)

    # -- the cycle ---------------------------------------------------------------------------------------------
    def step(self) -> None:
        """One 10 ms PLC cycle."""
        with self._lock:
            now = self.clock()
            rmap = self.config.register_map
            values = rmap.decode("holding", self.holding)
            control = rmap.unpack_bits("control", int(values["control"]))
            edge = {name: on and not self._previous_control[name] for name, on in control.items()}
            self._previous_control = control

            if control["estop"] and not self.estop_latched:
                self._trip(now, estop=True)
            if self.enabled and now - self.last_heartbeat_change > self.config.watchdog_timeout:
                self._trip(now, estop=False)
            heartbeat_fresh = now - self.last_heartbeat_change <= self.config.watchdog_timeout
            if edge["fault_reset"] or not self.config.latching:
                if self.watchdog_tripped and heartbeat_fresh:
                    self.watchdog_tripped = False
                if self.estop_latched and not control["estop"]:
                    self.estop_latched = False
                self._reset_since_trip = True
            latched = self.watchdog_tripped or self.estop_latched or self.drive_fault or self.steer_fault
            if not control["enable"] or latched:
                self.enabled = False
            elif (edge["enable"] or not self.config.latching) and self._reset_since_trip:
                self.enabled = True

            speed, steer = values["speed_setpoint"], values["steer_setpoint"]
            limits = self.config.motors
            limit_speed = rmap["speed_setpoint"].limit or limits.drive_speed_max
            limit_steer = min(rmap["steer_setpoint"].limit or limits.steer_max, limits.steer_max)
            self.setpoint_limited = abs(speed) > limit_speed + 1e-9 or abs(steer) > limit_steer + 1e-9
            speed = max(-limit_speed, min(limit_speed, speed))
            steer = max(-limit_steer, min(limit_steer, steer))
            if self.enabled and self.field_violated:
                self.target_speed, self.target_steer = 0.0, steer  # the scanner's stop: braking, not a trip
            elif self.enabled:
                self.target_speed, self.target_steer = speed, steer
            else:
                self.target_speed = 0.0  # ramp to a stop; steering stays where it is
                self.target_steer = float(self.motor.delta) if latched else self.target_steer
            self.motor = motors_step(self.motor, self.target_speed, self.target_steer, limits)
            travelled = abs(float(self.motor.v)) * limits.cycle
            self.odometer += travelled
            self.battery = max(0.0, self.battery - self.config.battery_drain * travelled)

    def _trip(self, now: float, estop: bool) -> None:
        if estop:
            self.estop_latched = True
        else:
            self.watchdog_tripped = True
        self.enabled = False
        self.trip_time = now
        self._reset_since_trip = False

    def set_field(self, violated: bool) -> None:
        with self._lock:
            self.field_violated = violated

    def inject_fault(self, drive: bool = False, steer: bool = False) -> None:
        with self._lock:
            self.drive_fault, self.steer_fault = drive, steer
