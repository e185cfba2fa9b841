"""What a controller is doing (``Mode``) and why it changed (``Reason``): one enum each, names and texts in them."""

from __future__ import annotations

from enum import IntEnum

from schemas import ControllerKind

__all__ = ["ControllerKind", "Mode", "Reason"]


class Mode(IntEnum):
    """The controller's mode, an integer in the law (arrays of them in a batch), a name on the bus."""

    GLOBAL = 0
    """Outside Ω_l: the global steering law (13) (or the robust controller's approach)."""
    LOCAL = 1
    """Inside Ω_l (or the robust controller's corridor): the local steering law (25)."""
    SETTLED = 2
    """At the goal: zero speed, steering held."""
    STAGING = 3
    """The robust controller's way to the staging pose on the goal's axis."""
    STOPPED = 4
    """No goal, or the command withheld (a stale or implausible pose, an e-stop)."""
    ROUTE = 5
    """Following a route on the site's layout, within its grant (then the arrival at its last node)."""

    @property
    def label(self) -> str:
        """The wire name (``schemas.messages.ControlMode``)."""
        return self.name.lower()


class Reason(IntEnum):
    """Why the robust controller changed its phase; ``text`` is what ``ControllerState.reason`` carries."""

    NONE = 0
    ENTERED_LOCAL = 1
    LEFT_LOCAL = 2
    ARRIVED = 3
    DISTURBED = 4
    HEADING_AT_GOAL = 5
    STOPPED_OFF_TOLERANCE = 6
    ON_STAGING = 7
    STAGING_TIMEOUT = 8
    OFF_AXIS = 9
    TRIM = 10

    @property
    def text(self) -> str:
        return _REASON_TEXT[self]


_REASON_TEXT: dict[Reason, str] = {
    Reason.NONE: "",
    Reason.ENTERED_LOCAL: "entered Ω_l",
    Reason.LEFT_LOCAL: "left Ω_l",
    Reason.ARRIVED: "inside the settle tolerance for the dwell time: zero speed, steering held",
    Reason.DISTURBED: "pushed outside the release band: approaching again",
    Reason.HEADING_AT_GOAL: "at the goal position with the heading outside Ω_l: re-approach from the staging pose",
    Reason.STOPPED_OFF_TOLERANCE: "stopped at the goal outside the tolerance: re-approach from the staging pose",
    Reason.ON_STAGING: "on the staging pose: approaching the goal along its axis",
    Reason.STAGING_TIMEOUT: "staging pose not reached in time: approaching the goal",
    Reason.OFF_AXIS: "off the goal's approach cone: going via the staging pose on its axis",
    Reason.TRIM: "stopped at the goal with a small heading error: trimming it over a short move along the axis",
}
