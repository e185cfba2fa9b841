"""The e-stop holds the dispatcher keeps on behalf of operators: one hold named ``dispatcher`` per truck,
published on change and repeated every ``ESTOP_REPEAT`` so that a release forged in its name is undone within
the command timeout (until the bus authenticates senders, nothing else can tell it from the real one)."""

from __future__ import annotations

import threading
from collections.abc import Callable

from schemas import EStop, now_ns

ESTOP_REPEAT = 0.25
"""s between repeats of a held e-stop."""
HOLD = "dispatcher"
"""The name of the dispatcher's hold on every truck it stops."""


class HeldEStops:
    """Which trucks the dispatcher holds; ``publish(vehicle, message)`` puts an ``EStop`` on the bus. Holds
    change and are published under one lock, so a repeat never follows a release."""

    def __init__(self, publish: Callable[[str, EStop], None]) -> None:
        self._publish = publish
        self._held: set[str] = set()
        self._lock = threading.Lock()
        self._last_repeat = 0.0

    def held(self) -> set[str]:
        with self._lock:
            return set(self._held)

    def set(self, vehicles: list[str], engaged: bool, reason: str) -> None:
        with self._lock:
            for vehicle in vehicles:
                (self._held.add if engaged else self._held.discard)(vehicle)
                self._send(vehicle, engaged, reason)

    def repeat(self, now: float) -> None:
        """Publish every hold again once ``ESTOP_REPEAT`` has passed since the last time (``now``: monotonic s)."""
        if now - self._last_repeat < ESTOP_REPEAT:
            return
        self._last_repeat = now
        with self._lock:
            for vehicle in sorted(self._held):
                self._send(vehicle, True, "held by the dispatcher")

    def _send(self, vehicle: str, engaged: bool, reason: str) -> None:
        self._publish(vehicle, EStop(stamp=now_ns(), vehicle=vehicle, engaged=engaged, source=HOLD, reason=reason))
