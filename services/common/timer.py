"""One loop timer paces every periodic loop and counts its overruns (the clock is injected)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class LoopTimer:
    """Fixed-rate pacing: ``wait()`` sleeps until the next tick; a tick already missed counts as an overrun.

    Ticks stay on the original grid (no drift); after an overrun the grid restarts from now.
    """

    period: float
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    overruns: int = 0
    ticks: int = 0
    _next: float | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not self.period > 0:
            raise ValueError(f"period must be > 0, got {self.period}")

    def start(self) -> float:
        now = self.clock()
        self._next = now + self.period
        return now

    @property
    def deadline(self) -> float:
        """When the current cycle ends."""
        if self._next is None:
            self.start()
        assert self._next is not None
        return self._next

    def wait(self, stop: Callable[[], bool] | None = None) -> float:
        """Sleep until the next tick; return the tick time."""
        if self._next is None:
            self.start()
        assert self._next is not None
        now = self.clock()
        self.ticks += 1
        if now > self._next:
            self.overruns += 1
            self._next = now + self.period
            return now
        remaining = self._next - now
        self.sleep(remaining)
        tick = self._next
        self._next += self.period
        return tick
