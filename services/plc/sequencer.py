"""The PLC's control word over time, as pure logic: when to raise ``enable`` and ``fault_reset``.

The rule that matters: the drive is enabled only by an edge that a *fresh command* asked for — a command that
arrived after whatever last made the truck stop (the service starting, the link reopening, an exchange failing,
the service stalling, a fault, an e-stop) — over a link that has been exchanging cleanly since. So a PLC whose
fault clears by itself, a link that comes back (or works only now and then) or a released e-stop never puts the
truck back in motion on their own.

Phases::

    start ──status──► standby ──fresh command──► settle ──pulse──► enable
                         ▲                                           │ latched fault
                         │            fault clears by itself         ▼
                       reset ◄──reset allowed── latched ◄────── (or e-stop)

A latched e-stop or drive/steer fault is reset only on request (an e-stop release); a latched communication
watchdog is reset when a fresh command shows the link is back. ``fault_reset`` is held until the PLC reports the
fault gone (at least ``pulse``, so a PLC scanning slower than this service cannot miss it). A PLC that has
reported its enabled bit and does not confirm an edge within ``confirm_timeout`` gets the edge again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

LATCHED_FAULTS = ("watchdog_tripped", "estop", "drive_fault", "steer_fault")
Phase = Literal["start", "standby", "settle", "enable", "latched", "reset"]


@dataclass
class EnableSequencer:
    pulse: float = 0.06
    confirm_timeout: float = 0.5
    reset_timeout: float = 1.0
    phase: Phase = "start"
    since: float = 0.0
    """When the current phase began (monotonic s): a command must have arrived after it to arm a standby."""
    retries: int = 0
    """Edges made again because the PLC did not confirm the enable, and resets it did not take."""
    echoes_enabled: bool = False
    """The PLC has reported itself enabled at least once: only then is a missing confirmation a missed edge
    (a PLC whose map has no meaningful ``enabled`` bit is never second-guessed)."""
    disarm_reason: str = "start"
    """Why the sequencer last left ``enable`` (for the operator)."""

    def _enter(self, phase: Phase, now: float) -> None:
        self.phase, self.since = phase, now

    def disarm(self, now: float, reason: str) -> None:
        """Drop ``enable`` until a command arrives after ``now`` (link reopened, exchange failed, a stall)."""
        if self.phase in ("enable", "settle", "standby", "start"):
            self._enter("standby" if self.phase != "start" else "start", now)
        self.disarm_reason = reason

    def control(
        self,
        status: dict[str, bool] | None,
        estop: bool,
        reset_requested: bool,
        command_at: float | None,
        now: float,
        steady: bool = True,
    ) -> tuple[bool, bool]:
        """(enable, fault_reset) for this cycle.

        ``status``: the PLC's last status (None: not read yet); ``estop``: an e-stop hold is engaged;
        ``reset_requested``: an e-stop release is waiting to be acted on; ``command_at``: when the latest
        accepted command arrived (monotonic s, None: none); ``now``: monotonic s; ``steady``: the link has
        exchanged cleanly for a while (a link that fails now and then does not get the drive back).
        """
        faults = {name for name in LATCHED_FAULTS if status is not None and status.get(name, False)}
        if status is not None and status.get("enabled", False):
            self.echoes_enabled = True
        fresh = steady and command_at is not None and command_at > self.since
        held = now - self.since
        if estop:
            if self.phase != "latched":
                self.disarm_reason = "estop"
            self._enter("latched", now)
            return False, False
        if self.phase == "start":
            if status is not None:
                self._enter("latched" if faults else "standby", now)
            return False, False
        if self.phase == "latched":
            if not faults:
                self._enter("standby", now)  # gone by itself: still needs a fresh command
            elif reset_requested or (faults == {"watchdog_tripped"} and fresh):
                self._enter("reset", now)
                return False, True
            return False, False
        if self.phase == "reset":
            if held >= self.pulse and not faults:
                self._enter("standby", now)
                return False, False
            if held > self.reset_timeout:
                self.retries += 1
                self._enter("latched", now)  # the PLC kept its fault (its cause persists); a request retries
                return False, False
            return False, True
        if faults:
            self.disarm_reason = "fault: " + ", ".join(sorted(faults))
            self._enter("latched", now)
            return False, False
        if self.phase == "standby":
            if fresh:
                if held >= self.pulse:
                    self._enter("enable", now)
                    return True, False
                self.phase = "settle"  # enable low for a whole pulse first; ``since`` stays
            return False, False
        if self.phase == "settle":
            if held >= self.pulse:
                self._enter("enable", now)
                return True, False
            return False, False
        # enable
        if status is None or status.get("enabled", False) or not self.echoes_enabled:
            self.since = now  # confirmed (or a PLC that does not echo it): keep it so
        elif held > self.confirm_timeout:
            self.retries += 1
            self._enter("settle", now)
            return False, False
        return True, False

    @property
    def enabled(self) -> bool:
        return self.phase == "enable"
