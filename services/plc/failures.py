"""When the PLC link's exchanges fail, said at once and then at most every ``remind_every`` s, not once per
cycle: a plc whose exchanges time out publishes no feedback, and the controller then aborts its goal as "plc
silent", so the plc's log must say why."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class ExchangeFailures:
    remind_every: float = 5.0
    count: int = 0
    """Failed exchanges in the current run of failures (0: exchanging)."""
    since: float = 0.0
    said_at: float = -math.inf
    said_in_run: bool = False

    def failed(self, now: float, error: str) -> str | None:
        """One failed exchange (``now``: monotonic s); a sentence to log, or ``None``."""
        self.count += 1
        if self.count == 1:
            self.since, self.said_in_run = now, False
        if now - self.said_at < self.remind_every:
            return None
        self.said_at = now
        first = not self.said_in_run
        self.said_in_run = True
        if first and self.count == 1:
            return f"PLC exchange failed ({error}): no feedback until it answers in time"
        return f"PLC exchanges failing for {now - self.since:.1f} s ({self.count} in a row; last: {error})"

    def succeeded(self, now: float) -> str | None:
        """One good exchange; a sentence when it ends a run of failures that was said."""
        count, self.count = self.count, 0
        if count < 2 or not self.said_in_run:
            return None
        return f"PLC exchanging again after {count} failed exchanges over {now - self.since:.1f} s"
