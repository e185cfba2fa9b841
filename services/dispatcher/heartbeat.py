"""The fleet heartbeat the dispatcher publishes: the dead-man every truck's controller must keep hearing (a truck
that does not hear the fleet cannot hear its e-stop either; ``services.controller.fleet_link``)."""

from __future__ import annotations

from collections.abc import Callable

from schemas import FleetHeartbeat, now_ns

HEARTBEAT_PERIOD = 0.2
"""s between heartbeats: five a second, so a truck's 1 s timeout spans several lost ones."""


class Heartbeat:
    """Publishes a ``FleetHeartbeat`` at most every ``period`` s of the caller's clock. It beats from the
    dispatcher's own loop, so a dispatcher that hangs stops beating and the trucks stop with it."""

    def __init__(self, publish: Callable[[FleetHeartbeat], None], source: str = "dispatcher",
                 period: float = HEARTBEAT_PERIOD) -> None:  # fmt: skip
        self._publish = publish
        self._source = source
        self.period = period
        self.seq = 0
        self._last: float | None = None

    def beat(self, now: float) -> bool:
        """Publish one heartbeat if ``period`` has passed since the last (``now``: monotonic s)."""
        if self._last is not None and now - self._last < self.period:
            return False
        self._last = now
        self.seq += 1
        self._publish(FleetHeartbeat(stamp=now_ns(), source=self._source, seq=self.seq))
        return True
