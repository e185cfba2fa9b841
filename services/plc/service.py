"""The actuation service: obeys fresh, in-sequence drive commands for its own vehicle, writes setpoints and the
heartbeat to the PLC every cycle (and at once on a new command, and at the moment a command expires), and
publishes ``ActuatorFeedback``. A periodic exchange that would hold the link when the next command is expected
waits for it (``CommandCadence``).

Anything it cannot trust becomes zero speed: a command the gate refuses (stale, from the future, out of
sequence, another epoch's, another truck's), an engaged e-stop hold, a failed exchange, a lost link, a stall of
this service. After any of those the drive is enabled again only by an edge a fresh command asks for. The PLC's
own watchdog stops the truck when this service stops writing.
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
from schemas.messages import SetpointReason
from services.common.estop import EStopHolds
from services.common.limits import PAPER_TRUCK, DriveLimits
from services.common.runtime import ServiceRuntime
from services.common.timer import LoopTimer
from services.plc.failures import ExchangeFailures
from services.plc.gate import CommandCadence, CommandGate
from services.plc.link import PlcError, PlcLink, PlcLinkConfig, PlcPortError, PlcStaleReplyError
from services.plc.registers import Feedback, Setpoints
from services.plc.sequencer import EnableSequencer

log = logging.getLogger(__name__)
STATUS_FIELDS = ("ready", "enabled", "watchdog_tripped", "estop", "drive_fault", "steer_fault", "field_violated")


@dataclass
class PlcServiceConfig:
    vehicle: str
    link: PlcLinkConfig
    rate: float = 20.0
    command_timeout: float = 0.25
    limits: DriveLimits = PAPER_TRUCK
    stall_limit: float = 0.2
    """s without a good exchange after which the drive needs a fresh enable edge (the PLC's watchdog may have
    tripped, and a PLC that does not latch would resume on its own)."""
    steady_exchanges: int = 4
    """Clean exchanges in a row after a failure before the drive may be enabled again ..."""
    steady_time: float = 0.5
    """... and s since the failure: a PLC whose replies come late answers some exchanges in time, by chance of
    the timing, and RTU has no transaction id to tell a late reply from a timely one."""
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
        self.gate = CommandGate(config.vehicle, timeout=config.command_timeout, limits=config.limits)
        self.estop = EStopHolds()
        self.release_pending = False
        """An e-stop release not yet acted on (the PLC's latched e-stop is reset, then a fresh command enables)."""
        self.sequencer = EnableSequencer()
        self.last_good_exchange: float | None = None
        self.good_streak = 0
        """Clean exchanges since the last failure (or since the link opened)."""
        self.last_failure = -math.inf
        self.cadence = CommandCadence()
        self.exchange_time = 0.0
        """The last exchange's duration, s (how long a periodic exchange holds the link)."""
        self.heartbeat = 0
        self.last_feedback: Feedback | None = None
        self.wake = threading.Event()
        self._lock = threading.Lock()
        self._backoff = config.backoff_initial
        self._next_attempt = -math.inf
        self.failing = ExchangeFailures()
        self._said_expiry = False
        """A driving command's expiry was logged (said once until a fresh command is obeyed)."""

    # -- bus callbacks (never block) -----------------------------------------------------------------------------
    def on_command(self, message: Message, key: str) -> None:
        assert isinstance(message, DriveCommand)
        now = self.clock()
        with self._lock:
            epoch = self.gate.epoch
            reason = self.gate.accept(message, now, now_ns())
            if reason is None:
                self.cadence.arrived(now)
        if reason is not None:
            self.runtime.health.reject(reason, f"{key} epoch {message.epoch} seq {message.seq}")
            return
        if message.epoch != epoch:
            self.runtime.health.count("epoch_changes")
            log.info("%s: obeying command epoch %d (was %s)", self.config.vehicle, message.epoch, epoch)
        self.wake.set()

    def on_estop(self, message: Message, key: str) -> None:
        assert isinstance(message, EStop)
        if message.vehicle != self.config.vehicle:
            self.runtime.health.reject("wrong_vehicle", key)
            return
        with self._lock:
            result = self.estop.apply(message, self.clock(), now_ns())
            if result.outcome == "released":
                self.gate.clear()  # nothing commanded before the release acts after it
                self.release_pending = True
            holds = self.estop.names()
        if result.outcome == "refused":
            self.runtime.health.reject(result.reason, result.detail)
            return
        if result.changed:
            state = "engaged" if message.engaged else "released"
            self.runtime.health.count(f"estop_{state}")
            log.warning("%s: e-stop %s by %s (holds: %s)", self.config.vehicle, state, message.source, holds or "none")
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
                    expires = self.gate.expires
                now = self.clock()
                at_expiry = expires is not None and now < expires < start
                wake_at = expires + 0.001 if at_expiry and expires is not None else start
                remaining = wake_at - now
                if remaining <= 0 or not self.wake.wait(remaining):
                    if at_expiry:
                        # The held command has just expired: write zero now, not at the next tick.
                        self.runtime.health.count("expiry_cycles")
                        timer.start()
                    elif start > timer.deadline:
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

    def _disarm(self, now: float, reason: str) -> None:
        """Drop enable until a fresh command over a steady link asks for it again (called under the lock)."""
        if self.sequencer.enabled:
            log.info("%s: drive disarmed: %s", self.config.vehicle, reason)
        self.sequencer.disarm(now, reason)

    def setpoints(self) -> tuple[Setpoints, SetpointReason]:
        """This cycle's control word and setpoints (zero unless a fresh command may be obeyed), and why."""
        now = self.clock()
        with self._lock:
            if (
                self.last_good_exchange is not None
                and now - self.last_good_exchange > self.config.stall_limit
                and self.sequencer.enabled
            ):
                self._disarm(now, f"no exchange for {now - self.last_good_exchange:.2f} s")
                self.runtime.health.count("stall_disarms")
            estop = self.estop.engaged
            speed, steer, gate_reason = self.gate.setpoints(now)
            held = self.gate.held
            if gate_reason == "command":
                self._said_expiry = False
            elif gate_reason == "command_timeout" and held is not None and held.v != 0.0 and not self._said_expiry:
                # The truck was being driven and the commands stopped (the controller or the onboard bus gone):
                # said here, in the plc's own log, since the bus may be what failed.
                log.warning(
                    "%s: drive command expired, none newer for %.2f s: speed setpoint zero",
                    self.config.vehicle,
                    now - held.received,
                )
                self._said_expiry = True
            status = self.last_feedback.status if self.last_feedback else None
            retries, phase_before = self.sequencer.retries, self.sequencer.phase
            steady = (
                self.good_streak >= self.config.steady_exchanges and now - self.last_failure >= self.config.steady_time
            )
            enable, fault_reset = self.sequencer.control(
                status, estop, self.release_pending, self.gate.received, now, steady
            )
            if self.sequencer.retries > retries:
                self.runtime.health.count("enable_retries")
            if self.sequencer.phase != phase_before:
                log.info(
                    "%s: drive %s → %s%s",
                    self.config.vehicle,
                    phase_before,
                    self.sequencer.phase,
                    f" ({self.sequencer.disarm_reason})" if self.sequencer.phase in ("standby", "latched") else "",
                )
            if enable and not estop:
                # Only now has the release been acted on: the PLC reported no latched fault and gets its edge.
                # (Cleared earlier, a stale status could send the sequencer back to "latched" with no request.)
                self.release_pending = False
            phase = self.sequencer.phase
        reason: SetpointReason = gate_reason  # type: ignore[assignment]
        if estop:
            reason = "estop"
        elif not enable:
            reason = "awaiting_command" if phase in ("start", "standby") else "disabled"
        if reason != "command":
            speed = 0.0
            self.runtime.health.count(f"zero:{reason}")
        self.heartbeat = (self.heartbeat + 1) % 65536
        setpoints = Setpoints(
            enable=enable, fault_reset=fault_reset, estop=estop, speed=speed, steer=steer, heartbeat=self.heartbeat
        )
        return setpoints, reason

    def cycle(self) -> Feedback | None:
        health = self.runtime.health
        if not self._ensure_open():
            return None
        setpoints, reason = self.setpoints()
        begin = self.clock()
        try:
            feedback = self.link.exchange(setpoints)
        except PlcPortError as error:
            self._lost(error)
            return None
        except PlcError as error:
            health.count("stale_replies" if isinstance(error, PlcStaleReplyError) else "exchange_failures")
            if (said := self.failing.failed(self.clock(), str(error))) is not None:
                log.warning("%s: %s", self.config.vehicle, said)
            with self._lock:
                self.good_streak = 0
                self.last_failure = self.clock()
                self._disarm(self.last_failure, f"exchange failed: {error}")  # unconfirmed: zero until it is
            return None
        now = self.clock()
        health.count("exchanges")
        if (said := self.failing.succeeded(now)) is not None:
            log.warning("%s: %s", self.config.vehicle, said)
        self.exchange_time = now - begin
        if self.link.last_limited:
            health.count("setpoints_clamped")
        with self._lock:
            self.last_feedback = feedback
            self.last_good_exchange = now
            self.good_streak += 1
            epoch = self.gate.epoch
            holds = self.estop.names()
        self._publish(feedback, setpoints, reason, epoch, holds)
        return feedback

    def _publish(
        self, feedback: Feedback, setpoints: Setpoints, reason: SetpointReason, epoch: int | None, holds: list[str]
    ) -> None:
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
            odometer=max(-3e6, min(3e6, feedback.odometer)),
            setpoint_reason=reason,
            command_epoch=epoch,
            estop_holds=holds,
            battery=None if feedback.battery is None else max(0.0, min(100.0, feedback.battery)),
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
        with self._lock:
            self._disarm(self.clock(), "link reopened")
            self.last_good_exchange = None
            self.good_streak = 0
        self._backoff = self.config.backoff_initial
        log.info("%s: PLC link open on %s", self.config.vehicle, self.config.link.url)
        return True

    def _lost(self, error: Exception) -> None:
        log.warning("%s: %s; reopening with backoff (the PLC watchdog holds the truck)", self.config.vehicle, error)
        self.runtime.health.count("port_errors")
        self.link.close()
        with self._lock:
            self.last_feedback = None
            self._disarm(self.clock(), "link lost")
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
