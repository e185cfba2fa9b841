"""The dispatcher's site: the layout and its traffic control, between the bus and the pure scheduler.

It turns operators' requests (a node, a station, a pose near a node) into destinations traffic control admits,
the fleet's poses and stops into what traffic control observes and freezes, and traffic control's plans into the
``Grant``, ``TrafficView`` and ``SiteLayout`` messages the dispatcher publishes. Pure of I/O: the dispatcher
service calls it under its lock, with its own clock.
"""

from __future__ import annotations

import math

from schemas.traffic import (
    Grant,
    LayoutArea,
    LayoutEdge,
    LayoutPoint,
    PlaceGoal,
    SiteLayout,
    TrafficEvent,
    TrafficView,
    TruckTraffic,
)
from schemas.vehicle import VehicleProfile
from services.common.site.geometry import outline
from services.common.site.layout import Site, SiteMap
from services.common.site.resources import ResourceTable
from services.common.site.routes import Motion, NoRoute, Router
from services.dispatcher.traffic.fleet import Destination
from services.dispatcher.traffic.grants import grant_message
from services.dispatcher.traffic.scheduler import NODE_RADIUS, Answer, Event, Traffic

POSE_TO_NODE = 0.5
"""m: a pose goal on a layout is to the node within this of it (else refused, naming the nearest)."""


def wrapped(angle: float) -> float:
    """``angle`` in (−π, π], as messages carry angles (a layout's π may be written 3.141593)."""
    value = math.remainder(angle, math.tau)
    return math.pi if value <= -math.pi else value


class SiteDesk:
    def __init__(self, site: Site, profile: VehicleProfile) -> None:
        self.site = site
        self.profile = profile
        self.vehicle_type = profile.name
        self.map: SiteMap = site.map_for(self.vehicle_type)
        self.table = ResourceTable({self.vehicle_type: self.map}, {self.vehicle_type: profile}, site.traffic)
        self.motion = Motion.for_profile(profile, site.traffic.rotation_threshold)
        self.router = Router(self.map, self.motion)
        self.traffic = Traffic(self.table, {self.vehicle_type: self.map}, {self.vehicle_type: self.router})
        self.goals: dict[str, str] = {}
        """vehicle → the goal id its plan drives (the one a terminal status of ends it)."""

    # -- the fleet -----------------------------------------------------------------------------------------------
    def know(self, vehicle: str) -> None:
        self.traffic.add(vehicle, self.vehicle_type, outline(self.profile))

    def observe(self, vehicle: str, pose: tuple[float, float, float], now: float) -> None:
        self.know(vehicle)
        self.traffic.observe(vehicle, *pose, now)

    def freeze(self, vehicle: str, reason: str | None) -> None:
        if vehicle in self.traffic.trucks:
            self.traffic.freeze(vehicle, reason)

    def ended(self, vehicle: str, goal_id: str) -> None:
        """A goal ended on the truck (reached, canceled, aborted): its plan is dropped."""
        if self.goals.get(vehicle) == goal_id:
            del self.goals[vehicle]
            self.traffic.finished(vehicle)

    # -- requests ------------------------------------------------------------------------------------------------
    def node_of(self, request: PlaceGoal) -> str:
        """The node a place goal names: its node, or its station's interaction node; ``KeyError`` with the
        reason."""
        if request.node is not None:
            if request.node not in self.map.nodes:
                raise KeyError(f"node {request.node!r} is not on layout {self.site.layout.layoutId!r}")
            return request.node
        assert request.station is not None
        if request.station not in self.map.stations:
            raise KeyError(f"station {request.station!r} is not on layout {self.site.layout.layoutId!r}")
        return self.map.stations[request.station][0]

    def node_near(self, x: float, y: float) -> str:
        """The node within ``POSE_TO_NODE`` of (x, y); ``KeyError`` naming the nearest ones."""
        near = self.map.nearest_nodes(x, y, 3)
        if near and near[0][0] <= POSE_TO_NODE:
            return near[0][1]
        names = ", ".join(f"{node} ({distance:.1f} m)" for distance, node in near)
        raise KeyError(
            f"({x:g}, {y:g}) is more than {POSE_TO_NODE} m from every node of layout "
            f"{self.site.layout.layoutId!r}: the nearest are {names}"
        )

    def node_at(self, node: str, x: float, y: float) -> str:
        """``node``, checked against the layout: it is on it, within ``POSE_TO_NODE`` of (x, y) (a VDA 5050
        order's node, with its position); ``KeyError`` with what does not match."""
        n = self.map.nodes.get(node)
        if n is None:
            raise KeyError(f"node {node!r} is not on layout {self.site.layout.layoutId!r}")
        if math.hypot(n.x - x, n.y - y) > POSE_TO_NODE:
            raise KeyError(f"node {node!r} is at ({n.x:g}, {n.y:g}) on layout {self.site.layout.layoutId!r}, "
                           f"not at ({x:g}, {y:g})")  # fmt: skip
        return node

    def choose(self, node: str, free: list[str]) -> str | None:
        """Of the ``free`` trucks, the one with the least route time to ``node``."""
        best, best_time = None, math.inf
        for vehicle in free:
            located = self.traffic.locate(vehicle) if vehicle in self.traffic.trucks else None
            if located is None or self.traffic.trucks[vehicle].plan is not None:
                continue
            time = self.router.times_from(located[0], located[1], [node]).get(node)
            if time is not None and time < best_time:
                best, best_time = vehicle, time
        return best

    def request(self, vehicle: str, node: str, heading: float | None, goal_id: str, now: float) -> Answer:
        if vehicle not in self.traffic.trucks or self.traffic.trucks[vehicle].pose is None:
            return Answer(False, f"{vehicle} has sent no pose yet: traffic control does not know where it is")
        answer = self.traffic.request(vehicle, Destination(node, heading, goal=goal_id), now)
        if answer.accepted:
            self.goals[vehicle] = goal_id
        return answer

    def cancel(self, vehicle: str) -> None:
        self.goals.pop(vehicle, None)
        if vehicle in self.traffic.trucks:
            self.traffic.cancel(vehicle)

    def arrival_heading(self, node: str, heading: float | None) -> float:
        """The heading a truck is expected in at ``node`` (the goal's ``theta``: the grant has the final word)."""
        if heading is None:
            theta = self.map.nodes[node].theta
            heading = theta if theta is not None else (self.map.headings(node) or [0.0])[0]
        return wrapped(heading)

    def route_time(self, vehicle: str, node: str) -> float | None:
        located = self.traffic.locate(vehicle)
        if located is None:
            return None
        try:
            return self.router.route(located[0], located[1], node).time
        except NoRoute:
            return None

    # -- messages ----------------------------------------------------------------------------------------------
    def grant(self, vehicle: str, stamp: int) -> Grant | None:
        t = self.traffic.trucks.get(vehicle)
        if t is None or t.plan is None:
            return None
        reason = t.wait.reason if t.wait is not None else ""
        return grant_message(vehicle, t.plan, t.granted, reason[:256], self.motion, stamp)

    @staticmethod
    def events(events: list[Event], stamp: int) -> list[TrafficEvent]:
        kinds = ("reroute", "evict", "deadlock", "deadlock_unresolved", "refused")
        return [
            TrafficEvent(stamp=stamp, kind=e.kind, vehicle=e.truck, text=e.text[:256])
            for e in events
            if e.kind in kinds
        ]

    def view(self, stamp: int) -> TrafficView:
        trucks = []
        for name, t in sorted(self.traffic.trucks.items()):
            plan = t.plan
            route = [plan.route.start, *(s.edge.end for s in plan.route.steps)] if plan is not None else []
            trucks.append(
                TruckTraffic(
                    vehicle=name,
                    route=route[:501],
                    granted_to=plan.node(t.granted) if plan is not None else None,
                    holds=self.traffic.holding(name)[:2000],
                    state=self.traffic.describe(name)[:256],
                    waiting_for=list(t.wait.trucks)[:100] if t.wait is not None else [],
                )
            )
        counters = dict(list(self.traffic.ledger.counters.items())[:64])
        return TrafficView(stamp=stamp, layout=self.site.layout.layoutId, trucks=trucks, counters=counters)

    def layout_message(self, stamp: int) -> SiteLayout:
        m = self.map
        return SiteLayout(
            stamp=stamp,
            layout=self.site.layout.layoutId,
            vehicle_type=self.vehicle_type,
            nodes=[
                LayoutPoint(id=n.id, x=n.x, y=n.y, theta=None if n.theta is None else wrapped(n.theta))
                for n in m.nodes.values()
            ],
            edges=[LayoutEdge(id=e.id, start=e.start, end=e.end, reverse=e.reverse) for e in m.edges.values()],
            stations={s: list(nodes) for s, nodes in m.stations.items()},
            parking=list(m.parking),
            keep_out=[
                LayoutArea(id=k.id, kind=k.kind, polygon=[(float(x), float(y)) for x, y in k.polygon])
                for k in self.site.file.keep_outs()
            ],
        )


__all__ = ["NODE_RADIUS", "POSE_TO_NODE", "SiteDesk", "wrapped"]
