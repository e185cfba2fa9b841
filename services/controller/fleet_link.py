"""The fleet heartbeat as the remote e-stop's dead-man, as pure logic.

An e-stop pressed at the fleet server reaches a truck only over the Wi-Fi; behind a rack, or with the fleet
server down, it does not. So the truck must keep hearing the fleet: the dispatcher publishes a heartbeat a few
times a second, and under the ``stop`` policy (the default, as for any remote e-stop) the controller holds the
truck at zero speed once no heartbeat has arrived for ``timeout`` seconds by its own clock, and drives on when
the heartbeat is back (a goal is paused, not aborted). Under ``continue`` the onboard loop ignores the fleet:
an active goal completes and its status is delivered when the link returns.

The dead-man is armed by the first heartbeat the controller hears (a truck that has never been part of a fleet,
the simulator's own closed loop, needs none), or from the start with ``required``. Nothing a heartbeat says is
used: its arrival is the signal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum


class CommsLoss(StrEnum):
    """What the truck does when it no longer hears the fleet."""

    STOP = "stop"
    """Hold at zero speed while the heartbeat is missing (the remote e-stop's dead-man)."""
    CONTINUE = "continue"
    """Keep driving the active goal on board; the fleet learns its outcome when the link returns."""


@dataclass(frozen=True)
class CommsLossPolicy:
    """The comms-loss policy of one truck. SI units."""

    policy: CommsLoss = CommsLoss.STOP
    timeout: float = 1.0
    """s without a heartbeat before the policy acts (the dispatcher beats every 0.2 s)."""
    required: bool = False
    """Armed from the start: the truck does not move before it has heard the fleet."""

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "policy", CommsLoss(self.policy))
        except ValueError:
            known = ", ".join(p.value for p in CommsLoss)
            raise ValueError(f"unknown comms-loss policy {self.policy!r}; known: {known}") from None
        if not (math.isfinite(self.timeout) and 0.0 < self.timeout <= 60.0):
            raise ValueError(f"comms-loss timeout must be in (0, 60] s, got {self.timeout!r}")


@dataclass
class FleetLink:
    """When the fleet was last heard (the receiver's monotonic clock, s) and whether the truck is held for it."""

    policy: CommsLossPolicy
    started: float
    """When the controller started: with ``required``, the silence counts from here."""
    heard: float | None = None
    held_since: float | None = None
    """When the policy began holding the truck (None: not holding)."""

    def on_heartbeat(self, now: float) -> str | None:
        """A heartbeat arrived; a notice when it ends a silence longer than the timeout (and a hold)."""
        silent = None if self.heard is None else now - self.heard
        self.heard = now
        if self.held_since is not None:
            held, self.held_since = now - self.held_since, None
            return f"fleet heartbeat back: driving on after {held:.1f} s held"
        if silent is not None and silent > self.policy.timeout:
            return f"fleet heartbeat back after {silent:.1f} s"
        return None

    def silent_for(self, now: float) -> float | None:
        """Seconds since the fleet was last heard; None while the dead-man is not armed."""
        if self.heard is not None:
            return now - self.heard
        return now - self.started if self.policy.required else None

    def hold(self, now: float) -> str | None:
        """The reason to hold the truck at zero speed now, or None to drive."""
        silent = self.silent_for(now)
        if self.policy.policy is CommsLoss.CONTINUE or silent is None or silent <= self.policy.timeout:
            return None
        if self.held_since is None:
            self.held_since = now
        heard = "never heard" if self.heard is None else f"silent for {silent:.1f} s"
        return f"fleet heartbeat lost ({heard}): holding (comms-loss policy stop after {self.policy.timeout:g} s)"

    @property
    def holding(self) -> bool:
        return self.held_since is not None
