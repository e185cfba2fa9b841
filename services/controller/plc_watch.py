"""What the controller learns from the plc's feedback, as pure logic: whether a goal can still be driven.

A goal whose truck cannot move must not stay active: once the plc has been heard from, a plc silent for
``silent_after`` or reporting a latched fault for ``fault_after`` aborts the goal with the reason. It also notices
when the plc obeys another command epoch than this controller's (a stranger's command, or an older controller
still running).
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas import ActuatorFeedback

FAULT_BITS = ("watchdog_tripped", "estop", "drive_fault", "steer_fault")


@dataclass
class PlcWatch:
    epoch: int
    silent_after: float = 2.0
    fault_after: float = 2.0
    last_seen: float | None = None
    fault_since: float | None = None
    faults: tuple[str, ...] = ()
    foreign_epoch: int | None = None
    """The other epoch the plc obeys while it obeys one (None: ours, or none)."""

    def on_feedback(self, feedback: ActuatorFeedback, now: float) -> str | None:
        """Take one feedback (``now``: monotonic s); a sentence when the plc starts obeying another epoch."""
        self.last_seen = now
        status = feedback.status
        faults = tuple(name for name in FAULT_BITS if getattr(status, name))
        if faults and not feedback.estop_holds:  # a held e-stop is the operator's, not a fault
            if self.fault_since is None:
                self.fault_since = now
            self.faults = faults
        else:
            self.fault_since, self.faults = None, ()
        foreign = (
            feedback.command_epoch
            if feedback.command_epoch not in (None, self.epoch) and feedback.setpoint_reason == "command"
            else None
        )
        notice = None
        if foreign is not None and foreign != self.foreign_epoch:
            notice = f"the plc obeys command epoch {foreign}, not this controller's {self.epoch}"
        self.foreign_epoch = foreign
        return notice

    def verdict(self, now: float) -> str | None:
        """Why the active goal cannot go on, or ``None``."""
        if self.last_seen is not None and now - self.last_seen > self.silent_after:
            return f"plc silent for {now - self.last_seen:.1f} s"
        if self.fault_since is not None and now - self.fault_since > self.fault_after:
            return f"plc fault for {now - self.fault_since:.1f} s: {', '.join(self.faults)}"
        return None
