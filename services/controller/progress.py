"""The progress check: a goal whose distance and heading error stop shrinking is aborted with the reason, as a
navigation stack's progress checker does. A truck that sits still, circles, or holds outside the tolerance is not
left driving (or waiting) for ever."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ProgressPolicy:
    """When a goal counts as stalled. SI units."""

    stall_time: float = 30.0
    """Seconds without progress after which the goal is aborted (0: never)."""
    distance: float = 0.02
    """Progress: the distance to the goal has shrunk by this much since the last progress, m ..."""
    heading: float = 0.02
    """... or the heading error by this much, rad; or the controller has begun another manoeuvre."""

    def __post_init__(self) -> None:
        for name in ("stall_time", "distance", "heading"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"progress {name} must be finite and >= 0, got {value!r}")


@dataclass
class ProgressCheck:
    """The last progress of one goal: the errors then, the manoeuvre then, and when (ns, the receiver's clock)."""

    policy: ProgressPolicy
    since: int
    distance: float = math.inf
    heading: float = math.inf
    manoeuvre: object = None

    def update(self, distance: float, heading: float, manoeuvre: object, now: int) -> str | None:
        """Record this sample; the reason to abort when the goal has made no progress for ``stall_time``.

        ``manoeuvre`` is what the controller is doing (its mode and reason): a change is progress, so a truck
        that drives away to a staging pose is not taken for a stalled one."""
        improved = distance <= self.distance - self.policy.distance or heading <= self.heading - self.policy.heading
        if improved or manoeuvre != self.manoeuvre:
            self.distance, self.heading, self.manoeuvre, self.since = distance, heading, manoeuvre, now
            return None
        idle = (now - self.since) / 1e9
        if self.policy.stall_time <= 0 or idle < self.policy.stall_time:
            return None
        return (
            f"stalled: no progress for {idle:.0f} s (distance {distance:.3f} m, heading error "
            f"{math.degrees(heading):.2f}°)"
        )
