"""The running simulator's floor: the trucks' bodies (the profile's outline, forks included) and the site's
keep-outs. A contact is a collision: the truck is held as by its bumper (``BUMPER_HOLD``) and the contact is
reported; each truck's protective field ahead of its direction of travel is the PLC's ``field_violated`` input,
which holds the drive at zero whatever the command. Reported as ``Collision`` messages (kind ``truck``,
``keep_out`` or ``field``) by ``forkfleet sim serve``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from schemas.site import KeepOut
from services.common.site.geometry import outline
from sim.bodies import Bodies, BodyReport
from sim.fleet import SimVehicle

BUMPER_HOLD = 5.0
"""s a truck that touched something is held at zero before it may move again."""


@dataclass(frozen=True)
class FloorEvent:
    vehicle: str
    kind: Literal["truck", "keep_out", "field"]
    """A contact (with a truck or a keep-out) or a protective-field stop."""
    other: str
    x: float
    y: float


class FloorWatch:
    def __init__(self, vehicles: Sequence[SimVehicle], keep_outs: Sequence[KeepOut] = ()) -> None:
        self.vehicles = list(vehicles)
        names = [v.spec.vehicle for v in self.vehicles]
        self.bodies = Bodies(names, [outline(v.spec.profile) for v in self.vehicles], keep_outs)
        self.bumped_until = dict.fromkeys(names, -math.inf)
        self.in_field = dict.fromkeys(names, False)
        self.counts: Counter[str] = Counter()
        self.least_distance = math.inf
        self._last: tuple[np.ndarray, np.ndarray, BodyReport] | None = None

    def step(self, now: float) -> list[FloorEvent]:
        """Check the floor once (``now``: monotonic s); set every truck's field input; the new events."""
        poses = np.array([v.pose() for v in self.vehicles], dtype=float)
        speeds = np.array([v.plc.applied[0] * math.cos(v.plc.applied[1]) for v in self.vehicles])
        if self._last is not None and np.array_equal(poses, self._last[0]) and np.array_equal(speeds, self._last[1]):
            report = self._last[2]  # nothing moved: the same bodies, fields and distances as last time
        else:
            report = self.bodies.check(poses, speeds)
            self._last = (poses, speeds, report)
        self.least_distance = min(self.least_distance, report.least_distance)
        touching: dict[str, tuple[Literal["truck", "keep_out"], str, float, float]] = {}
        for contact in report.contacts:
            kind: Literal["truck", "keep_out"] = "truck" if contact.kind == "truck" else "keep_out"
            touching.setdefault(contact.first, (kind, contact.second, contact.x, contact.y))
            if kind == "truck":
                touching.setdefault(contact.second, (kind, contact.first, contact.x, contact.y))
        events = []
        for i, vehicle in enumerate(self.vehicles):
            name = vehicle.spec.vehicle
            if name in touching and now >= self.bumped_until[name]:
                kind, other, x, y = touching[name]
                events.append(FloorEvent(name, kind, other, x, y))
                self.counts["collisions"] += 1
                self.bumped_until[name] = now + BUMPER_HOLD
            hit = report.fields[i]
            if hit is not None and not self.in_field[name]:
                events.append(FloorEvent(name, "field", hit, float(poses[i, 0]), float(poses[i, 1])))
                self.counts["field_stops"] += 1
            self.in_field[name] = hit is not None
            vehicle.plc.set_field(hit is not None or now < self.bumped_until[name])
        return events
