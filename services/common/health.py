"""Health counters of a service, turned into ``Health`` messages; rejected inputs are logged once per reason
per second.

Counter names may come from the bus (a rejected payload's field names end up in its reason), so every name is
made a valid ``Name`` here and the number of distinct names is bounded: whatever a payload says, the service's
``Health`` stays publishable and its memory bounded.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from schemas import Health, now_ns
from schemas.common import MAX_NAME
from schemas.messages import MAX_COUNTERS

log = logging.getLogger(__name__)
_UNSAFE = re.compile(r"[^A-Za-z0-9_.:-]")
OTHER = "other"
"""Where counts go once ``MAX_COUNTERS`` distinct names are in use."""


def counter_name(text: str) -> str:
    """``text`` as a valid counter name: unsafe characters replaced by ``_``, cut to 64 characters."""
    return _UNSAFE.sub("_", text[:MAX_NAME]) or "unnamed"


def _bounded_add(counter: Counter[str], name: str, n: int) -> str:
    if name not in counter and len(counter) >= MAX_COUNTERS - 1:
        name = OTHER
    counter[name] += n
    return name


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
        name = counter_name(name)
        with self._lock:
            _bounded_add(self.counters, name, n)

    def received(self) -> None:
        with self._lock:
            self.rx += 1

    def sent(self) -> None:
        with self._lock:
            self.tx += 1

    def reject(self, reason: str, detail: str = "") -> None:
        """Count a refused input; log it at most once per reason per second."""
        now = self.clock()
        with self._lock:
            reason = _bounded_add(self.rejected, counter_name(reason), 1)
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
            for name, value in counters.items():
                _bounded_add(self.counters, counter_name(name), value)

    def message(self) -> Health:
        with self._lock:
            return Health(
                stamp=now_ns(),
                service=self.service,
                vehicle=self.vehicle,
                rx=self.rx,
                tx=self.tx,
                rejected=dict(self.rejected.most_common(MAX_COUNTERS)),
                overruns=self.overruns,
                counters=dict(self.counters.most_common(MAX_COUNTERS)),
                uptime=max(0.0, self.clock() - self._started),
            )
