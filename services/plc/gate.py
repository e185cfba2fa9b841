"""What the PLC is allowed to obey: command checks, e-stop latching and the enable sequence, as pure logic."""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas import DriveCommand, EStop

LATCHED_FAULTS = ("watchdog_tripped", "estop", "drive_fault", "steer_fault")


@dataclass
class CommandGate:
    """Accepts drive commands and turns the latest one into setpoints, or into zero with the reason."""

    vehicle: str
    timeout_ns: int = 300_000_000
    last_seq: int = -1
    command: DriveCommand | None = None

    def accept(self, command: DriveCommand, now_ns: int) -> str | None:
        """``None`` if accepted, else the rejection reason (the command is not obeyed)."""
        if command.vehicle != self.vehicle:
            return "wrong_vehicle"
        if command.seq <= self.last_seq:
            return "out_of_sequence"
        if now_ns - command.stamp > self.timeout_ns:
            return "stale"
        self.last_seq = command.seq
        self.command = command
        return None

    def setpoints(self, now_ns: int) -> tuple[float, float, str]:
        """(speed, steer, reason): the current command while fresh, else zero speed with the steering held."""
        if self.command is None:
            return 0.0, 0.0, "no_command"
        if now_ns - self.command.stamp > self.timeout_ns:
            return 0.0, self.command.delta, "command_timeout"
        return self.command.v, self.command.delta, "ok"


@dataclass
class EStopState:
    """E-stop from any number of sources: engaged while any source holds it."""

    engaged_by: set[str] = field(default_factory=set)
    release_pending: bool = False

    def update(self, message: EStop) -> None:
        was = bool(self.engaged_by)
        if message.engaged:
            self.engaged_by.add(message.source)
        else:
            self.engaged_by.discard(message.source)
        if was and not self.engaged_by:
            self.release_pending = True

    @property
    def engaged(self) -> bool:
        return bool(self.engaged_by)


@dataclass
class EnableSequencer:
    """The control word over time, confirmed against the PLC's status.

    A latched PLC fault is reset only on request (an e-stop release): ``fault_reset`` is held high until the status
    shows the fault gone (at least ``pulse`` seconds, so a PLC scanning slower than this service cannot miss it);
    then ``enable`` is held low for ``pulse`` and raised. If a PLC that reports its enabled state does not report
    it within ``confirm_timeout`` (it missed the edge), the edge is made again. A PLC that starts clean gets the
    same sequence.
    """

    pulse: float = 0.06
    confirm_timeout: float = 0.5
    reset_timeout: float = 1.0
    phase: str = "start"
    """start → settle → enable; latched → (reset requested) reset → settle → enable."""
    since: float = 0.0
    retries: int = 0
    """Edges made again because the PLC did not confirm the enable, and resets it did not take."""
    echoes_enabled: bool = False
    """The PLC has reported itself enabled at least once: only then is a missing confirmation a missed edge
    (a PLC whose map has no meaningful ``enabled`` bit is never second-guessed)."""

    def _enter(self, phase: str, now: float) -> None:
        self.phase, self.since = phase, now

    def control(
        self, status: dict[str, bool] | None, estop: bool, reset_requested: bool, now: float
    ) -> tuple[bool, bool]:
        """(enable, fault_reset) for this cycle, given the PLC's last status and the time ``now`` in seconds."""
        latched = status is not None and any(status.get(name, False) for name in LATCHED_FAULTS)
        if status is not None and status.get("enabled", False):
            self.echoes_enabled = True
        held = now - self.since
        if estop:
            self._enter("latched", now)
            return False, False
        if self.phase == "start":
            if status is not None:
                self._enter("latched" if latched else "settle", now)
            return False, False
        if self.phase == "latched":
            if not latched:
                self._enter("settle", now)
            elif reset_requested:
                self._enter("reset", now)
                return False, True
            return False, False
        if self.phase == "reset":
            if held >= self.pulse and not latched:
                self._enter("settle", now)
                return False, False
            if held > self.reset_timeout:
                self.retries += 1
                self._enter("latched", now)  # the PLC kept its fault (its cause persists); a pending request retries
                return False, False
            return False, True
        if self.phase == "settle":
            if held >= self.pulse:
                self._enter("enable", now)
                return True, False
            return False, False
        # enable
        if latched:
            self._enter("latched", now)
            return False, False
        if status is None or status.get("enabled", False) or not self.echoes_enabled:
            self.since = now  # confirmed (or a PLC that does not echo it): keep it so
        elif held > self.confirm_timeout:
            self.retries += 1
            self._enter("settle", now)
            return False, False
        return True, False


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
