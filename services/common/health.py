"""Health counters of a service, turned into ``Health`` messages; rejected inputs are logged once per reason
per second."""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from schemas import Health, now_ns

log = logging.getLogger(__name__)


@dataclass
class HealthTracker:
    service: str
    vehicle: str
    clock: Callable[[], float] = time.monotonic
    rx: int = 0
    tx: int = 0
    overruns: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    counters: Counter[str] = field(default_factory=Counter)
    _last_logged: dict[str, float] = field(default_factory=dict)
    _started: float = field(default=0.0)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self) -> None:
        self._started = self.clock()

    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self.counters[name[:64]] += n

    def received(self) -> None:
        with self._lock:
            self.rx += 1

    def sent(self) -> None:
        with self._lock:
            self.tx += 1

    def reject(self, reason: str, detail: str = "") -> None:
        """Count a refused input; log it at most once per reason per second."""
        reason = reason[:64]
        now = self.clock()
        with self._lock:
            self.rejected[reason] += 1
            last = self._last_logged.get(reason)
            if last is not None and now - last < 1.0:
                return
            self._last_logged[reason] = now
            total = self.rejected[reason]
        log.warning("%s: rejected input (%s, %d so far): %s", self.service, reason, total, detail[:200])

    def replace_counters(self, counters: dict[str, int]) -> None:
        """Swap in a fresh set of service counters (the recorder recomputes its totals)."""
        with self._lock:
            self.counters.clear()
            self.counters.update({name[:64]: value for name, value in counters.items()})

    def message(self) -> Health:
        with self._lock:
            return Health(
                stamp=now_ns(),
                service=self.service,
                vehicle=self.vehicle,
                rx=self.rx,
                tx=self.tx,
                rejected=dict(self.rejected.most_common(64)),
                overruns=self.overruns,
                counters=dict(self.counters.most_common(64)),
                uptime=max(0.0, self.clock() - self._started),
            )
