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
    """The control word over cycles: a latched PLC fault is reset only on request (an e-stop release), and the
    drive is enabled by a fresh edge after that; a PLC that starts clean is enabled after one disabled cycle."""

    phase: str = "start"
    """start → enable; latched → (reset requested) reset → settle → enable."""

    def control(self, status: dict[str, bool] | None, estop: bool, reset_requested: bool) -> tuple[bool, bool]:
        """(enable, fault_reset) for this cycle, given the PLC's last status."""
        latched = status is not None and any(status.get(name, False) for name in LATCHED_FAULTS)
        if estop:
            self.phase = "latched"
            return False, False
        if self.phase == "start":
            self.phase = "latched" if latched else ("enable" if status is not None else "start")
            return False, False
        if self.phase == "enable":
            if latched:
                self.phase = "latched"
                return False, False
            return True, False
        if self.phase == "latched":
            if reset_requested or not latched:
                self.phase = "reset" if latched else "settle"
                return False, latched
            return False, False
        if self.phase == "reset":
            self.phase = "settle"
            return False, False
        self.phase = "enable"  # settle: one cycle with enable low, then the edge
        return False, False
