"""The actuation service: obeys fresh, in-sequence drive commands for its own vehicle, writes setpoints and the
heartbeat to the PLC every cycle (and at once on a new command), and publishes ``ActuatorFeedback``. A periodic
exchange that would hold the link when the next command is expected waits for it (``CommandCadence``).

Anything it cannot trust becomes zero speed: a stale, out-of-sequence or foreign command, an engaged e-stop, a
lost link. The PLC's own watchdog stops the truck when this service stops writing.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from schemas import ActuatorFeedback, DriveCommand, EStop, Message, StatusBits, now_ns
from schemas.keys import CMD, ESTOP, FEEDBACK
from services.common.runtime import ServiceRuntime
from services.common.timer import LoopTimer
from services.plc.gate import CommandCadence, CommandGate, EnableSequencer, EStopState
from services.plc.link import PlcError, PlcLink, PlcLinkConfig, PlcPortError
from services.plc.registers import Feedback, Setpoints

log = logging.getLogger(__name__)
STATUS_FIELDS = ("ready", "enabled", "watchdog_tripped", "estop", "drive_fault", "steer_fault")


@dataclass
class PlcServiceConfig:
    vehicle: str
    link: PlcLinkConfig
    rate: float = 20.0
    command_timeout: float = 0.3
    backoff_initial: float = 0.1
    backoff_max: float = 1.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate <= 100.0:
            raise ValueError(f"rate must be within 1–100 Hz, got {self.rate}")
        if not 0.05 <= self.command_timeout <= 5.0:
            raise ValueError("command timeout must be within 0.05–5 s")


class ActuationService:
    def __init__(
        self, config: PlcServiceConfig, runtime: ServiceRuntime, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config
        self.runtime = runtime
        self.clock = clock
        self.link = PlcLink(config.link)
        self.gate = CommandGate(config.vehicle, timeout_ns=round(config.command_timeout * 1e9))
        self.estop = EStopState()
        self.sequencer = EnableSequencer()
        self.cadence = CommandCadence()
        self.exchange_time = 0.0
        """The last exchange's duration, s (how long a periodic exchange holds the link)."""
        self.heartbeat = 0
        self.last_feedback: Feedback | None = None
        self.wake = threading.Event()
        self._lock = threading.Lock()
        self._backoff = config.backoff_initial
        self._next_attempt = -math.inf

    # -- bus callbacks (never block) -----------------------------------------------------------------------------
    def on_command(self, message: Message, key: str) -> None:
        assert isinstance(message, DriveCommand)
        with self._lock:
            reason = self.gate.accept(message, now_ns())
            if reason is None:
                self.cadence.arrived(self.clock())
        if reason is not None:
            self.runtime.health.reject(reason, f"{key} seq {message.seq}")
            return
        self.wake.set()

    def on_estop(self, message: Message, key: str) -> None:
        assert isinstance(message, EStop)
        if message.vehicle != self.config.vehicle:
            self.runtime.health.reject("wrong_vehicle", key)
            return
        with self._lock:
            before = self.estop.engaged
            self.estop.update(message)
            changed = before != self.estop.engaged
        if changed:
            log.warning(
                "%s: e-stop %s by %s", self.config.vehicle, "engaged" if message.engaged else "released", message.source
            )
            self.wake.set()

    # -- the loop --------------------------------------------------------------------------------------------
    def run(self) -> None:
        self.runtime.subscribe(CMD, self.on_command)
        self.runtime.subscribe(ESTOP, self.on_estop)
        timer = LoopTimer(1.0 / self.config.rate, clock=self.clock)
        timer.start()
        try:
            while not self.runtime.stop_event.is_set():
                self.cycle()
                with self._lock:
                    start = self.cadence.hold_until(timer.deadline, self.exchange_time)
                remaining = start - self.clock()
                if remaining <= 0 or not self.wake.wait(remaining):
                    if start > timer.deadline:
                        # Held for a command that did not come: the periodic cycle now, the grid from here.
                        self.runtime.health.count("periodic_held")
                        timer.start()
                    else:
                        timer.wait()
                else:
                    # A command cycle also wrote the heartbeat: the next periodic one is a period from now, so a
                    # command stream at the loop rate costs one exchange per command, not two.
                    self.runtime.health.count("command_cycles")
                    timer.start()
                self.wake.clear()
                self.runtime.health.overruns = timer.overruns
        finally:
            self._shutdown()

    def setpoints(self) -> Setpoints:
        """This cycle's control word and setpoints (zero unless a fresh command may be obeyed)."""
        with self._lock:
            estop = self.estop.engaged
            reset = self.estop.release_pending
            speed, steer, reason = self.gate.setpoints(now_ns())
            status = self.last_feedback.status if self.last_feedback else None
            retries = self.sequencer.retries
            enable, fault_reset = self.sequencer.control(status, estop, reset, self.clock())
            if self.sequencer.retries > retries:
                self.runtime.health.count("enable_retries")
            if enable and not estop:
                # Only now has the release been acted on: the PLC reported no latched fault and gets its edge.
                # (Cleared earlier, a stale status could send the sequencer back to "latched" with no request.)
                self.estop.release_pending = False
        if estop or not enable:
            speed = 0.0
        if reason != "ok":
            self.runtime.health.count(f"zero:{reason}")
        self.heartbeat = (self.heartbeat + 1) % 65536
        return Setpoints(
            enable=enable, fault_reset=fault_reset, estop=estop, speed=speed, steer=steer, heartbeat=self.heartbeat
        )

    def cycle(self) -> Feedback | None:
        health = self.runtime.health
        if not self._ensure_open():
            return None
        setpoints = self.setpoints()
        begin = self.clock()
        try:
            feedback = self.link.exchange(setpoints)
        except PlcPortError as error:
            self._lost(error)
            return None
        except PlcError as error:
            health.count("exchange_failures")
            log.debug("%s: %s", self.config.vehicle, error)
            return None
        health.count("exchanges")
        self.exchange_time = self.clock() - begin
        if self.link.last_limited:
            health.count("setpoints_clamped")
        with self._lock:
            self.last_feedback = feedback
        self._publish(feedback, setpoints)
        return feedback

    def _publish(self, feedback: Feedback, setpoints: Setpoints) -> None:
        faults = [
            name
            for name in ("watchdog_tripped", "estop", "drive_fault", "steer_fault", "setpoint_limited")
            if feedback.status.get(name)
        ]
        message = ActuatorFeedback(
            stamp=now_ns(),
            vehicle=self.config.vehicle,
            v=max(-10.0, min(10.0, feedback.speed)),
            delta=max(-1.57, min(1.57, feedback.steer)),
            v_setpoint=setpoints.speed,
            delta_setpoint=max(-1.57, min(1.57, setpoints.steer)),
            status=StatusBits(**{name: feedback.status.get(name, False) for name in STATUS_FIELDS}),
            faults=faults,
            heartbeat_echo=feedback.heartbeat_echo,
            odometer=feedback.odometer,
        )
        self.runtime.publish(FEEDBACK, message)

    def _ensure_open(self) -> bool:
        if self.link.is_open:
            return True
        if self.clock() < self._next_attempt:
            return False
        try:
            self.link.open()
        except PlcPortError as error:
            self._lost(error)
            return False
        self.runtime.health.count("port_opens")
        if self.runtime.health.counters["port_opens"] > 1:
            self.runtime.health.count("reconnects")
        self._backoff = self.config.backoff_initial
        log.info("%s: PLC link open on %s", self.config.vehicle, self.config.link.url)
        return True

    def _lost(self, error: Exception) -> None:
        log.warning("%s: %s; reopening with backoff (the PLC watchdog holds the truck)", self.config.vehicle, error)
        self.runtime.health.count("port_errors")
        self.link.close()
        with self._lock:
            self.last_feedback = None
        self._next_attempt = self.clock() + self._backoff
        self._backoff = min(self.config.backoff_max, self._backoff * 2.0)

    def _shutdown(self) -> None:
        """On a clean stop, command zero speed and drop enable before closing the link."""
        if self.link.is_open:
            try:
                self.link.write(Setpoints(heartbeat=self.heartbeat + 1))
            except PlcError as error:
                log.warning("%s: final zero setpoint not written: %s", self.config.vehicle, error)
        self.link.close()
