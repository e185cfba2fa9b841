"""What the PLC is allowed to obey, as pure logic: the command gate (freshness, order, epochs, limits) and the
cadence of the plc loop. The enable sequence is in ``sequencer``; e-stop holds in ``services.common.estop``."""

from __future__ import annotations

from dataclasses import dataclass

from schemas import DriveCommand
from services.common.limits import PAPER_TRUCK, DriveLimits

GateReason = str
"""A refusal's counter name: ``wrong_vehicle``, ``future_stamp``, ``stale``, ``out_of_sequence``,
``sequence_jump``, ``epoch_busy``."""


@dataclass(frozen=True)
class HeldCommand:
    command: DriveCommand
    v: float
    delta: float
    """The command's speed and steering within the truck's limits."""
    received: float
    """The plc's monotonic time of arrival, s."""
    expires: float
    """Monotonic time after which it is no longer obeyed, s."""


@dataclass
class CommandGate:
    """Accepts drive commands and turns the latest one into setpoints, or into zero with the reason.

    Freshness is judged by this service's own monotonic clock: a command acts for at most ``timeout`` after
    it arrived (less if its stamp says it was already old), whatever its stamp claims. A stamp further than
    ``max_skew`` in the future, or older than ``timeout``, is refused. ``seq`` orders commands within one
    *epoch* (one controller's run); a command of another epoch is taken only while the truck is held at zero
    (no command, an expired one, or a zero one), so a controller restart drives again once its old commands
    are void and a stranger's command cannot take over a moving truck. Within an epoch a jump of more than
    ``max_gap`` while a command is in force is refused (a forged ``seq`` of 2⁶³−1 would otherwise void every
    later legitimate command); once the held command has expired the sequence may start again.
    """

    vehicle: str
    timeout: float = 0.25
    max_skew: float = 0.1
    max_gap: int = 100
    limits: DriveLimits = PAPER_TRUCK
    held: HeldCommand | None = None
    epoch: int | None = None
    last_seq: int = -1
    epoch_changes: int = 0
    resyncs: int = 0
    clamped: int = 0

    def accept(self, command: DriveCommand, now: float, wall_ns: int) -> GateReason | None:
        """``None`` if accepted, else the refusal's reason. ``now``: monotonic s; ``wall_ns``: wall clock, ns."""
        if command.vehicle != self.vehicle:
            return "wrong_vehicle"
        age = (wall_ns - command.stamp) / 1e9
        if age < -self.max_skew:
            return "future_stamp"
        if age > self.timeout:
            return "stale"
        in_force = self.held is not None and now <= self.held.expires
        if command.epoch == self.epoch:
            if command.seq <= self.last_seq:
                if in_force:
                    return "out_of_sequence"
                self.resyncs += 1  # the held command has expired: the epoch's sequence starts again
            elif in_force and command.seq > self.last_seq + self.max_gap:
                return "sequence_jump"
        else:
            at_rest = self.held is None or not in_force or self.held.v == 0.0
            if not at_rest:
                return "epoch_busy"
            if self.epoch is not None:
                self.epoch_changes += 1
            self.epoch = command.epoch
        v, delta, limited = self.limits.clamp(command.v, command.delta)
        self.clamped += limited
        self.last_seq = command.seq
        life = self.timeout - max(0.0, age)
        self.held = HeldCommand(command, v, delta, now, now + life)
        return None

    def clear(self) -> None:
        """Void the held command (an e-stop release): only a command that arrives after this may act."""
        if self.held is not None:
            self.held = HeldCommand(self.held.command, 0.0, self.held.delta, self.held.received, -1.0)

    @property
    def expires(self) -> float | None:
        """When the held command stops being obeyed (monotonic s), or ``None``."""
        return None if self.held is None or self.held.expires < 0 else self.held.expires

    @property
    def received(self) -> float | None:
        """When the held command arrived (monotonic s), or ``None``."""
        return None if self.held is None or self.held.expires < 0 else self.held.received

    def setpoints(self, now: float) -> tuple[float, float, str]:
        """(speed, steer, reason): the held command while in force, else zero speed with the steering held."""
        held = self.held
        if held is None:
            return 0.0, 0.0, "no_command"
        if now > held.expires:
            return 0.0, held.delta, "command_timeout"
        return held.v, held.delta, "command"


@dataclass
class CommandCadence:
    """When the next drive command is due, from the intervals of the last ones.

    Localisation at 10 Hz and the plc loop at 20 Hz are phase-locked: after a command cycle the periodic cycle
    falls due again just as the next command arrives, which then waits for that exchange to finish. A periodic
    exchange that would still hold the link when the command is expected waits for it instead (at most
    ``max_hold``; the command's own exchange writes the heartbeat and reads the feedback as well).
    """

    guard: float = 0.003
    """s: the command's expected arrival is trusted to within this."""
    max_hold: float = 0.01
    """s: the longest a periodic exchange is put off (the PLC watchdog allows hundreds of ms)."""
    smoothing: float = 0.2
    last: float | None = None
    interval: float | None = None

    def arrived(self, now: float) -> None:
        if self.last is not None:
            gap = now - self.last
            self.interval = gap if self.interval is None else self.interval + self.smoothing * (gap - self.interval)
        self.last = now

    def hold_until(self, deadline: float, exchange_time: float) -> float:
        """When the periodic exchange due at ``deadline`` should start: ``deadline``, or just after the expected
        command when that would arrive while the exchange (lasting ``exchange_time``) holds the link."""
        if self.last is None or self.interval is None:
            return deadline
        expected = self.last + self.interval
        if deadline - self.guard <= expected <= deadline + exchange_time + self.guard:
            return min(expected + self.guard, deadline + self.max_hold)
        return deadline
