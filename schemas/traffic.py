"""Messages of traffic control: a truck's grant (its route and how far it may drive it), a goal to a node or a
station, the fleet's traffic view (who holds what, who waits for whom), the site's layout as the recording keeps
it, and the simulator's collisions and protective-field stops."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, model_validator

from schemas.common import (
    DEFAULT_MAX_AGE,
    Angle,
    Count,
    MaxAge,
    Message,
    Metres,
    Reason,
    Stamp,
    ToleranceHeading,
    TolerancePosition,
    VehicleId,
)
from schemas.messages import ControllerKind, GoalId

LayoutId = Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[^\s/]{1,128}$")]
"""A LIF node, edge or station id as forkfleet carries it (no spaces or slashes)."""
MAX_STEPS = 500
Turn = Annotated[float, Field(ge=-math.pi, le=math.pi)]


class GrantStep(Message):
    """One edge of a route, as the truck drives it."""

    SCHEMA = "forkfleet.GrantStep"

    edge: LayoutId
    node: LayoutId
    """Its end node ..."""
    x: Metres
    y: Metres
    """... and where that is."""
    heading: Angle
    """The body's heading on the edge."""
    reverse: bool = False
    """Driven backwards (forks trailing)."""
    max_speed: float = Field(gt=0.0, le=10.0, description="m/s")
    turn: Turn = 0.0
    """rad turned on the spot before driving it (on its start node)."""


class Grant(Message):
    """A truck's route and how far it may drive it: steps 1…``granted`` (0: none yet). Published by the
    dispatcher when it changes and every second; the truck's controller never drives past the granted steps.
    A new ``revision`` replaces the route ahead and keeps the steps already granted."""

    SCHEMA = "forkfleet.Grant"

    stamp: Stamp
    vehicle: VehicleId
    goal_id: GoalId
    revision: GoalId
    start: LayoutId
    start_x: Metres
    start_y: Metres
    steps: list[GrantStep] = Field(max_length=MAX_STEPS)
    final_turn: Turn = 0.0
    granted: int = Field(ge=0, le=MAX_STEPS, strict=True)
    reason: Reason = ""
    """Why it is not granted further (``waiting for forklift-2 at N7``)."""

    @model_validator(mode="after")
    def _within(self) -> Grant:
        if self.granted > len(self.steps):
            raise ValueError(f"granted {self.granted} is beyond the route's {len(self.steps)} steps")
        return self


class PlaceGoal(Message):
    """A goal to a node or a station of the site's layout: the dispatcher routes it and drives it under its
    traffic control (``any`` truck: the free one with the least route time to the station)."""

    SCHEMA = "forkfleet.PlaceGoal"

    stamp: Stamp
    goal_id: GoalId
    vehicle: Annotated[str, Field(pattern=r"^(any|[a-z0-9][a-z0-9_-]{0,62})$")]
    node: LayoutId | None = None
    station: LayoutId | None = None
    tolerance_position: TolerancePosition = 0.05
    tolerance_heading: ToleranceHeading = 0.02
    controller: ControllerKind | None = Field(default=None, strict=False)
    max_speed: float | None = Field(default=None, gt=0.0, le=10.0)
    heading: Angle | None = None
    """The heading to arrive in (``None``: the node's, from the layout, else any)."""
    source: Annotated[str, Field(max_length=64)] = "cli"
    max_age: MaxAge = DEFAULT_MAX_AGE

    @model_validator(mode="after")
    def _one_place(self) -> PlaceGoal:
        if (self.node is None) == (self.station is None):
            raise ValueError("a place goal names exactly one of node or station")
        if self.station is None and self.vehicle == "any":
            raise ValueError("'any' truck can be sent to a station only (the one with the least route time)")
        return self


class TruckTraffic(Message):
    SCHEMA = "forkfleet.TruckTraffic"

    vehicle: VehicleId
    route: list[LayoutId] = Field(default_factory=list, max_length=MAX_STEPS + 1)
    """The nodes of its route, from where it started."""
    granted_to: LayoutId | None = None
    holds: list[Annotated[str, Field(max_length=160)]] = Field(default_factory=list, max_length=2000)
    """The resources it holds (``N7``, ``edge N7-N8``, ``N7 (turning)``)."""
    state: Reason = ""
    """``idle``, ``granted to N9 of S-A03``, ``waiting for forklift-2 at N7``, ``e-stopped``…"""
    waiting_for: list[VehicleId] = Field(default_factory=list, max_length=100)
    waiting_since: Stamp | None = None


class TrafficView(Message):
    """The fleet's traffic as the dispatcher sees it, on every change and once a second."""

    SCHEMA = "forkfleet.TrafficView"

    stamp: Stamp
    layout: LayoutId
    trucks: list[TruckTraffic] = Field(default_factory=list, max_length=1000)
    counters: dict[Annotated[str, Field(max_length=64)], Count] = Field(default_factory=dict, max_length=64)


class TrafficEvent(Message):
    """A deadlock found and resolved (or not), a truck routed around an obstacle, an idle truck moved off."""

    SCHEMA = "forkfleet.TrafficEvent"

    stamp: Stamp
    kind: Literal["reroute", "evict", "deadlock", "deadlock_unresolved", "refused"]
    vehicle: VehicleId
    text: Reason


class LayoutPoint(Message):
    SCHEMA = "forkfleet.LayoutPoint"

    id: LayoutId
    x: Metres
    y: Metres
    theta: Angle | None = None


class LayoutEdge(Message):
    SCHEMA = "forkfleet.LayoutEdge"

    id: LayoutId
    start: LayoutId
    end: LayoutId
    reverse: bool = False


class LayoutArea(Message):
    SCHEMA = "forkfleet.LayoutArea"

    id: Annotated[str, Field(max_length=64)]
    kind: Annotated[str, Field(max_length=32)] = "rack"
    polygon: list[tuple[Metres, Metres]] = Field(min_length=3, max_length=10_000)


class SiteLayout(Message):
    """The layout the fleet runs on (one vehicle type's view), published by the dispatcher at start and every 30 s
    so that every recording can draw it."""

    SCHEMA = "forkfleet.SiteLayout"

    stamp: Stamp
    layout: LayoutId
    vehicle_type: LayoutId
    nodes: list[LayoutPoint] = Field(max_length=20_000)
    edges: list[LayoutEdge] = Field(max_length=40_000)
    stations: dict[LayoutId, list[LayoutId]] = Field(default_factory=dict, max_length=20_000)
    parking: list[LayoutId] = Field(default_factory=list, max_length=20_000)
    keep_out: list[LayoutArea] = Field(default_factory=list, max_length=10_000)


class Collision(Message):
    """The simulator's bumper: two bodies (or a body and a keep-out) in contact, or a protective-field stop."""

    SCHEMA = "forkfleet.Collision"

    stamp: Stamp
    vehicle: VehicleId
    kind: Literal["truck", "keep_out", "field"]
    other: Annotated[str, Field(max_length=64)]
    x: Metres
    y: Metres
