"""Is a pose one the truck could be at? Pure logic, applied to every pose before the control law sees it.

Refused, each counted by its reason:

- ``future_pose``: stamped further ahead of this host's clock than ``max_skew``;
- ``outside_workspace``: beyond the site's workspace (plus a margin);
- ``pose_jump`` / ``heading_jump``: further from the last accepted pose than the truck can travel (its speed and
  yaw-rate limits, with a margin, plus the sensor's noise) in the time between them. The time is this host's
  monotonic time between arrivals, or the poses' own stamps where those say more time passed (a burst of poses
  delayed together), but never more than ``max_stamp_credit`` beyond the arrivals.

A run of ``reject_run`` refusals in a row is reported (the service stops the truck and aborts its goal with the
reason); the reference is then dropped, so the next pose starts afresh (a truck relocalised or moved by hand).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class PlausibilityLimits:
    speed: float = 1.0
    """The truck's top speed, m/s."""
    yaw_rate: float = 0.83
    """Its top yaw rate, rad/s (v_max · sin δ_max / l for the paper's truck)."""
    margin: float = 1.5
    """Factor on both rates (slip, a jerk of the sensor's mount)."""
    position_noise: float = 0.05
    """m allowed on top: several σ of the NAV200's 8 mm."""
    heading_noise: float = 0.05
    """rad allowed on top."""
    workspace: tuple[float, float, float, float] = (-100.0, 100.0, -100.0, 100.0)
    workspace_margin: float = 5.0
    max_skew: float = 0.1
    """s a pose's stamp may be ahead of this host's clock."""
    max_stamp_credit: float = 0.3
    """s the stamps may add to the time between arrivals."""
    reject_run: int = 5
    """Refusals in a row that stop the truck (half a second of poses at 10 Hz)."""


@dataclass
class PoseCheck:
    limits: PlausibilityLimits = field(default_factory=PlausibilityLimits)
    reference: tuple[float, float, float, float, int] | None = None
    """The last accepted pose: x, y, θ, its arrival (monotonic s) and its stamp (ns)."""
    run: int = 0
    """Refusals in a row."""

    def check(self, x: float, y: float, theta: float, stamp: int, now: float, wall_ns: int) -> str | None:
        """``None`` if the pose is plausible (it becomes the reference), else the reason it is refused."""
        reason = self._reason(x, y, theta, stamp, now, wall_ns)
        if reason is None:
            self.reference = (x, y, theta, now, stamp)
            self.run = 0
            return None
        self.run += 1
        return reason

    @property
    def run_reached(self) -> bool:
        return self.run >= self.limits.reject_run

    def restart(self) -> None:
        """Forget the reference (after a run was acted on, or after the poses stopped for a while)."""
        self.reference = None
        self.run = 0

    def _reason(self, x: float, y: float, theta: float, stamp: int, now: float, wall_ns: int) -> str | None:
        lim = self.limits
        if (stamp - wall_ns) / 1e9 > lim.max_skew:
            return "future_pose"
        x_min, x_max, y_min, y_max = lim.workspace
        m = lim.workspace_margin
        if not (x_min - m <= x <= x_max + m and y_min - m <= y <= y_max + m):
            return "outside_workspace"
        if self.reference is None:
            return None
        rx, ry, rtheta, rnow, rstamp = self.reference
        elapsed = max(0.0, now - rnow)
        by_stamps = max(0.0, (stamp - rstamp) / 1e9)
        elapsed = max(elapsed, min(by_stamps, elapsed + lim.max_stamp_credit))
        if math.hypot(x - rx, y - ry) > lim.margin * lim.speed * elapsed + lim.position_noise:
            return "pose_jump"
        turn = abs(math.remainder(theta - rtheta, math.tau))
        if turn > lim.margin * lim.yaw_rate * elapsed + lim.heading_noise:
            return "heading_jump"
        return None
