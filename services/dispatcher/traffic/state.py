"""What traffic control knows of the fleet: each truck's pose, plan, grant and wait, the state as the safety
check sees it, and what people are told. The base of ``scheduler.Traffic``."""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from schemas.site import TrafficSettings
from services.common.site.layout import SiteMap
from services.common.site.resources import ResourceTable
from services.common.site.routes import Router
from services.dispatcher.traffic.fleet import Destination, Ledger, TruckTraffic, Wait
from services.dispatcher.traffic.plan import Plan
from services.dispatcher.traffic.safety import Move, Mover, Verdict, check

POSE_FRESH = 1.0
"""s: an older pose releases nothing (the truck may have moved since)."""
NODE_RADIUS = 0.5
"""m: a truck this close to a node stands on it (a goal from there starts on the layout)."""
RETRY = 0.5
"""s between tries of a waiting admission or re-route."""
KEEP_CLEAR_AFTER = 2.0
"""s a truck waits before the others keep clear of where it goes next (they do not stop there) ..."""
PRIORITY_AFTER = 10.0
"""... and before they no longer enter it at all, but for the trucks it waits for itself."""
JOINT_RETRY = 5.0
"""s before trucks that could not be admitted together are tried together again, unless one of them moved or
changed its destination."""
VERDICTS_KEPT = 512
"""Safety verdicts remembered by their inputs: most checks repeat one made a tick before (measured at 16 trucks:
7 in 10), since a waiting truck is checked again every tick and the state changes only when a grant or release
does."""
JOINT_DETOUR = 60.0
"""s added for each part of an edge in the others' way when trucks waiting for each other are routed together."""


@dataclass(frozen=True)
class Answer:
    accepted: bool
    reason: str = ""
    pending: bool = False


@dataclass(frozen=True)
class Event:
    kind: str
    """``reroute``, ``evict``, ``deadlock`` (detected and resolved) or ``deadlock_unresolved``."""
    truck: str
    text: str


@dataclass
class TickResult:
    changed: list[str]
    """Trucks whose plan or grant changed (their grant is to be sent)."""
    events: list[Event]
    evictions: list[tuple[str, Destination]]


class TrafficState:
    def __init__(
        self,
        table: ResourceTable,
        maps: Mapping[str, SiteMap],
        routers: Mapping[str, Router],
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.table = table
        self.maps = dict(maps)
        self.routers = dict(routers)
        self.settings: TrafficSettings = table.settings
        self.trucks: dict[str, TruckTraffic] = {}
        self.ledger = Ledger()
        self.witness: tuple[Move, ...] = ()
        """The moves that last showed the state safe (checked again first)."""
        self._perf = clock
        self._revisions = 0
        self._joint_at = 0.0
        self._joint_failed: dict[frozenset[tuple[str, str, str]], float] = {}
        """Groups that could not be admitted together (each truck, where it stands, where it goes), and when."""
        self._giving: tuple[str, ...] = ()
        """The trucks the one being extended gives way to (set by ``tick``)."""
        self._verdicts: OrderedDict[Hashable, Verdict] = OrderedDict()
        """The last ``VERDICTS_KEPT`` verdicts by everything the check reads (it is a pure function of them)."""

    # -- the fleet ---------------------------------------------------------------------------------------------------
    def add(self, truck: str, vehicle_type: str, corners: NDArray[np.float64]) -> None:
        if vehicle_type not in self.maps:
            raise ValueError(f"{truck}: vehicle type {vehicle_type!r} has no layout here")
        self.trucks.setdefault(truck, TruckTraffic(truck, vehicle_type, corners))

    def observe(self, truck: str, x: float, y: float, theta: float, now: float) -> None:
        t = self.trucks[truck]
        t.see(x, y, theta, now)
        if t.plan is None:
            t.update_occupancy(self.table)

    def freeze(self, truck: str, reason: str | None) -> None:
        """The truck cannot move (``reason``), or can again (``None``)."""
        self.trucks[truck].frozen = reason

    def locate(self, truck: str) -> tuple[str, float] | None:
        """The node the truck stands on (within ``NODE_RADIUS``) and its heading; ``None`` off the layout."""
        t = self.trucks[truck]
        if t.pose is None:
            return None
        x, y, theta = t.pose
        near = self.maps[t.vehicle_type].nearest_nodes(x, y, 1)
        if not near or near[0][0] > NODE_RADIUS:
            return None
        return near[0][1], theta

    def reserved_by(self, node: str, vehicle_type: str, exclude: str = "") -> str | None:
        """Who has ``node`` as destination, or stands on it idle ("reserved by forklift-2")."""
        mask = self.table.conflict_mask(self._standing(vehicle_type, node))
        for other in self.trucks.values():
            if other.truck == exclude:
                continue
            target = other.plan.destination if other.plan is not None else 0
            if other.pending is not None and other.pending.node == node:
                return f"reserved by {other.truck}"
            if target & mask:
                return f"reserved by {other.truck}"
            if other.plan is None and other.occupancy & self._standing(vehicle_type, node):
                return f"occupied by {other.truck}" + (f" ({other.frozen})" if other.frozen else "")
        return None

    def _standing(self, vehicle_type: str, node: str) -> int:
        out = 0
        for i in self.table.node_any(vehicle_type, node):
            out |= 1 << i
        return out

    def cancel(self, truck: str) -> None:
        """The truck's goal ended (reached, canceled or aborted): it drops its plan and holds what its body covers."""
        t = self.trucks[truck]
        t.plan, t.pending, t.wait, t.granted, t.released = None, None, None, 0, 0
        t.occupancy_pose = None
        t.update_occupancy(self.table)

    finished = cancel

    finished = cancel

    def _obstacles(self, remaining: int, truck: str) -> tuple[str, ...]:
        """The fixed obstacles (idle, e-stopped, offline trucks) in the way of ``remaining``."""
        return tuple(
            o.truck
            for o in self.trucks.values()
            if o.truck != truck and (o.plan is None or o.frozen) and remaining & o.holds(self.table)
        )

    def _blocked_reason(self, trucks: tuple[str, ...]) -> str:
        if not trucks:
            return "waiting for a truck in the way"
        parts = [f"{o} ({self._standing_why(o)})" for o in trucks]
        return f"waiting for {', '.join(parts)}"

    def _standing_why(self, truck: str) -> str:
        t = self.trucks[truck]
        if t.frozen:
            return t.frozen
        return f"standing, waiting to set off for {t.pending.node}" if t.pending is not None else "standing idle"

    def _movers(self) -> list[tuple[Mover, int]]:
        """Every truck with a plan that can move, and what it holds now (as conflicts)."""
        out = []
        for t in self.trucks.values():
            if t.plan is None or t.frozen is not None:
                continue
            out.append((mover(t.truck, t.plan, t.released, t.granted), t.holds(self.table)))
        return out

    def _fixed(self, exclude: str | frozenset[str] = "") -> int:
        skip = {exclude} if isinstance(exclude, str) else exclude
        mask = 0
        for t in self.trucks.values():
            if t.truck not in skip and (t.plan is None or t.frozen is not None):
                mask |= t.holds(self.table)
        return mask

    def _others_holds(self, truck: str) -> int:
        mask = 0
        for t in self.trucks.values():
            if t.truck != truck:
                mask |= t.holds(self.table)
        return mask

    def _verdict(
        self, override: Mapping[str, tuple[Mover, int]] | None = None, exclude_fixed: str | frozenset[str] = ""
    ) -> Verdict:
        pairs = [p for p in self._movers() if not override or p[0].truck not in override]
        pairs += list((override or {}).values())
        holds = {m.truck: held for m, held in pairs}
        fixed = self._fixed(exclude=exclude_fixed)
        # A mover's steps and stands are its plan's (a revision is never reused) from ``base`` on.
        key = (
            tuple((m.truck, m.revision, m.base, m.hold, m.remaining, held) for m, held in pairs),
            fixed,
            self.witness,
        )
        verdict = self._verdicts.get(key)
        if verdict is not None:
            self._verdicts.move_to_end(key)
            return verdict
        verdict = self._verdicts[key] = check([m for m, _ in pairs], fixed, holds, self.witness)
        if len(self._verdicts) > VERDICTS_KEPT:
            self._verdicts.popitem(last=False)
        return verdict

    @staticmethod
    def _acceptable(after: Verdict, before: Verdict, truck: str) -> bool:
        """No worse than now: nobody newly stuck or barred, and ``truck`` itself can finish."""
        return (
            after.stuck <= before.stuck
            and after.blocked <= before.blocked
            and truck not in after.stuck
            and truck not in after.blocked
        )

    @staticmethod
    def _set_wait(t: TruckTraffic, reason: str, trucks: tuple[str, ...], node: str, now: float, need: int) -> None:
        since = t.wait.since if t.wait is not None else now
        t.wait = Wait(reason, trucks, node, since, need)

    def free_parking(self, truck: str) -> str | None:
        """The nearest parking place no one has as destination or stands on, by route time."""
        t = self.trucks[truck]
        site_map = self.maps[t.vehicle_type]
        located = self.locate(t.truck)
        if located is None:
            return None
        free = [p for p in site_map.parking if p != located[0] and self.reserved_by(p, t.vehicle_type, t.truck) is None]
        times = self.routers[t.vehicle_type].times_from(located[0], located[1], free)
        return min(times, key=lambda p: times[p]) if times else None

    def holding(self, truck: str) -> list[str]:
        t = self.trucks[truck]
        return self.table.labels(t.held()) if t.plan is not None else []

    def describe(self, truck: str) -> str:
        t = self.trucks[truck]
        if t.frozen:
            return t.frozen
        if t.wait is not None:
            return t.wait.reason
        if t.plan is None:
            return "idle"
        if t.granted >= t.plan.last:
            return f"granted to {t.plan.route.end}"
        return f"granted to {t.plan.node(t.granted)} of {t.plan.route.end}"


def mover(truck: str, plan: Plan, released: int, granted: int) -> Mover:
    """A truck as the safety play sees it: from the end of its grant on."""
    hold = plan.hold - granted if plan.hold and plan.hold >= granted else -1
    return Mover(truck, plan.revision, granted, plan.steps[granted:], plan.stands[granted:],
                 plan.remaining[plan.step_of(released)], hold)  # fmt: skip
