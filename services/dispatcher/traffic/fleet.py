"""What traffic control knows of each truck: where it is, what it holds, its plan and grant, and why it waits.
Pure state and small geometric helpers; ``scheduler.Traffic`` changes it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import Polygon

from services.common.site.geometry import footprint, grown
from services.common.site.resources import ResourceTable
from services.dispatcher.traffic.plan import Plan

MOVED = 0.02
"""m (and rad / 10): a truck that moved less than this keeps the occupancy computed before."""


@dataclass(frozen=True)
class Destination:
    node: str
    heading: float | None = None
    """The heading to arrive in (``None``: the layout's, else any)."""
    goal: str = ""
    """The goal id it drives."""
    reason: str = ""
    """Why it was asked for (an eviction says so)."""


@dataclass
class Wait:
    reason: str
    """For people: ``waiting for forklift-2 at N7``."""
    trucks: tuple[str, ...] = ()
    """The trucks in the way."""
    node: str = ""
    since: float = 0.0
    next: int = 0
    """What it asks for next (resources): a truck that has waited long gets it before the others."""


@dataclass
class TruckTraffic:
    truck: str
    vehicle_type: str
    corners: NDArray[np.float64]
    pose: tuple[float, float, float] | None = None
    pose_time: float = -math.inf
    _body: Polygon | None = None
    frozen: str | None = None
    """Why it cannot move (e-stopped, faulted, offline); ``None``: it can."""
    plan: Plan | None = None
    granted: int = 0
    """The last step of the plan it may drive."""
    released: int = 0
    """The first resource it still holds, as a position in the plan's ``sequence``: it holds from there to the
    end of step ``granted``."""
    occupancy: int = 0
    """Without a plan: every resource its body is in the way of (fixed until it has a plan)."""
    occupancy_pose: tuple[float, float, float] | None = None
    pending: Destination | None = None
    pending_since: float = 0.0
    wait: Wait | None = None
    reroute_at: float = 0.0
    holds_cache: tuple[tuple[str, int, int], int] | None = None
    release_checked: tuple[object, ...] = ()
    """What the last release check saw (plan, holdings, pose to the cm): the same again needs no new check."""

    # -- what it holds -------------------------------------------------------------------------------------------
    def held(self) -> int:
        """The resources it holds (its plan's granted steps not yet released), as a bit set."""
        if self.plan is None:
            return 0
        return self.plan.held(self.released, self.granted)

    def holds(self, table: ResourceTable) -> int:
        """Every resource in conflict with what it holds: with a plan, what its granted steps exclude; without,
        its occupancy."""
        if self.plan is None:
            return self.occupancy
        key = (self.plan.revision, self.released, self.granted)
        if self.holds_cache is None or self.holds_cache[0] != key:
            self.holds_cache = (key, table.conflict_mask(self.held()))
        return self.holds_cache[1]

    def remaining(self) -> int:
        assert self.plan is not None
        return self.plan.remaining[self.plan.step_of(self.released)]

    def at_node(self) -> str:
        """Where it stops if it gets no further grant."""
        assert self.plan is not None
        return self.plan.node(self.granted)

    # -- geometry ------------------------------------------------------------------------------------------------
    def see(self, x: float, y: float, theta: float, now: float) -> None:
        self.pose, self.pose_time = (x, y, theta), now
        self._body = None

    @property
    def body(self) -> Polygon | None:
        """The footprint at the last pose (made when first asked for)."""
        if self._body is None and self.pose is not None:
            self._body = footprint(self.corners, *self.pose)
        return self._body

    def moved_since_occupancy(self) -> bool:
        if self.pose is None:
            return False
        if self.occupancy_pose is None:
            return True
        (x, y, t), (x0, y0, t0) = self.pose, self.occupancy_pose
        return math.hypot(x - x0, y - y0) > MOVED or abs(math.remainder(t - t0, math.tau)) > MOVED / 10

    def update_occupancy(self, table: ResourceTable) -> None:
        """What a truck without a plan is in the way of: every resource whose area comes within the clearance of
        its body grown by the margin (of every vehicle type: a stray truck is everyone's obstacle)."""
        if self.body is None or not self.moved_since_occupancy():
            return
        shape = grown(self.body, table.settings.margin)
        self.occupancy = table.near(shape, table.settings.clearance)
        self.occupancy_pose = self.pose

    def progress(self) -> float:
        """m along its plan from the start to where it is now (its pose projected on the legs it holds or is
        about to drive)."""
        plan = self.plan
        assert plan is not None
        first = max(1, plan.step_of(self.released))
        travelled = plan.length_to(first - 1)
        if self.pose is None or plan.last == 0:
            return travelled
        x, y, _ = self.pose
        best, where = math.inf, travelled
        for k in range(first, min(self.granted + 1, plan.last) + 1):
            leg = plan.legs[k - 1]
            sx, sy = plan.point(k - 1)
            dx, dy = math.cos(leg.edge.direction), math.sin(leg.edge.direction)
            t = min(max((x - sx) * dx + (y - sy) * dy, 0.0), leg.length)
            off = math.hypot(x - (sx + t * dx), y - (sy + t * dy))
            if off < best:
                best, where = off, travelled + t
            travelled += leg.length
        return where


def covered(table: ResourceTable, body: Polygon, mask: int) -> bool:
    """Whether ``body`` lies within the areas of ``mask``'s resources."""
    union = table.union(mask)
    return union is not None and bool(union.covers(body))


@dataclass
class Ledger:
    """Counts and timings traffic control reports (health counters, the benchmark's figures)."""

    decisions: list[float] = field(default_factory=list)
    """s each grant decision took (the benchmark reads and clears it)."""
    counters: dict[str, int] = field(default_factory=dict)

    def count(self, name: str, n: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + n
