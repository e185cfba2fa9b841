"""Routes on the layout: the least-time way from where a truck stands to a node, on the layout's directed edges,
with the truck's heading on each edge as the layout gives it.

The search runs on the edges' line graph (networkx's Dijkstra): a vertex is "has just driven edge E", so that the
cost of going on from E1 to E2 can depend on both — nothing where the heading carries on (a pass-through, no
stop), a stop where the direction of travel reverses, a stop and a turn on the spot where the heading changes
(allowed only where both edges let the truck rotate at that node, LIF §8.3.9). Driving an edge costs its length
over its speed (the edge's ``maxSpeed`` or the truck's limit, whichever is lower); a stop costs the time lost
braking to it and speeding up from it; a turn the steering wheel's swing to the lock and back and the turn itself
(``Motion``). Pure: the graph is built once per layout and vehicle type.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import networkx as nx

from schemas.lif import RotationAtNode
from schemas.vehicle import PAPER_TRUCK, VehicleProfile
from services.common.limits import rest_to_rest_time
from services.common.pivot import MAX_TURN
from services.common.site.layout import MapEdge, SiteMap

Vertex = tuple[str, str]


class NoRoute(ValueError):
    """No way there; the message says why."""


@dataclass(frozen=True)
class Motion:
    """What a move costs the truck, from its profile."""

    v_max: float
    accel: float
    braking: float
    steer_time: float
    """s for the wheel to swing from straight to the lock."""
    wheelbase: float
    turn_speed: float = 1.0
    """m/s of the drive wheel while turning on the spot (the route follower's)."""
    rotation_threshold: float = math.radians(15.0)

    @classmethod
    def for_profile(cls, profile: VehicleProfile = PAPER_TRUCK, rotation_threshold: float | None = None) -> Motion:
        s = profile.steering
        steer = s.delta_max / s.rate + s.rate / s.accel  # at the rate limit, plus the ramp up and down
        extra = {} if rotation_threshold is None else {"rotation_threshold": rotation_threshold}
        return cls(
            profile.drive.v_max, profile.drive.accel, profile.drive.braking, steer, profile.geometry.wheelbase, **extra
        )

    def speed(self, edge: MapEdge) -> float:
        return min(self.v_max, edge.max_speed) if edge.max_speed is not None else self.v_max

    def drive_time(self, edge: MapEdge) -> float:
        return edge.length / self.speed(edge)

    def stop_time(self, speed: float) -> float:
        """Time lost to a stop from ``speed``: braking to it and speeding up again, against cruising."""
        return speed / (2.0 * self.accel) + speed / (2.0 * self.braking)

    def turn_time(self, angle: float) -> float:
        """Turning on the spot by ``angle``: the wheel to the lock, the drive wheel's arc l·|Δθ|, the wheel back."""
        arc = self.wheelbase * abs(angle)
        return 2.0 * self.steer_time + float(rest_to_rest_time(arc, self.accel, self.braking, self.turn_speed))


@dataclass(frozen=True)
class RouteStep:
    edge: MapEdge
    turn: float
    """rad the truck turns on the spot at the edge's start node before driving it (0: none)."""
    stop: bool
    """The truck stops at the start node first (a turn, a reversal, or the route's start)."""


@dataclass(frozen=True)
class Route:
    vehicle_type: str
    start: str
    start_heading: float
    steps: tuple[RouteStep, ...]
    final_turn: float
    """rad turned on the spot at the last node to the heading the layout asks for there (0: none)."""
    time: float
    """s the route takes by the cost model (stops and turns included)."""

    @property
    def end(self) -> str:
        return self.steps[-1].edge.end if self.steps else self.start

    @property
    def final_heading(self) -> float:
        last = self.steps[-1].edge.heading if self.steps else self.start_heading
        return math.remainder(last + self.final_turn, math.tau)

    def nodes(self) -> list[str]:
        return [self.start, *(step.edge.end for step in self.steps)]

    def length(self) -> float:
        return sum(step.edge.length for step in self.steps)


def turn_angle(frm: float, to: float, at_end: RotationAtNode, at_start: RotationAtNode) -> float | None:
    """The turn on the spot from heading ``frm`` to ``to`` that both rotation rules allow (the shorter way when
    both ways are), or ``None``; never more than ``MAX_TURN``."""
    ccw = math.remainder(to - frm, math.tau) % math.tau  # in [0, 2π)
    allowed = {RotationAtNode.BOTH, RotationAtNode.CCW, RotationAtNode.CW}
    if at_end not in allowed or at_start not in allowed:
        return None
    ways = []
    if at_end in (RotationAtNode.BOTH, RotationAtNode.CCW) and at_start in (RotationAtNode.BOTH, RotationAtNode.CCW):
        ways.append(ccw)
    if at_end in (RotationAtNode.BOTH, RotationAtNode.CW) and at_start in (RotationAtNode.BOTH, RotationAtNode.CW):
        ways.append(ccw - math.tau)
    ways = [w for w in ways if abs(w) <= MAX_TURN]
    return min(ways, key=abs) if ways else None


class Router:
    """Least-time routes on one vehicle type's layout."""

    def __init__(self, site_map: SiteMap, motion: Motion) -> None:
        self.map = site_map
        self.motion = motion
        self.graph: Any = nx.DiGraph()
        for edge in site_map.edges.values():
            self.graph.add_edge(("at", edge.start), ("edge", edge.id))
            self.graph.add_edge(("edge", edge.id), ("end", edge.end))
            for after in site_map.out_edges[edge.end]:
                cost = self._transition(edge, after)
                if cost is not None:
                    self.graph.add_edge(("edge", edge.id), ("edge", after.id), cost=cost + motion.drive_time(after))

    def _transition(self, before: MapEdge, after: MapEdge) -> float | None:
        """Seconds to go on from ``before`` to ``after`` at their shared node (``None``: not allowed)."""
        change = math.remainder(after.heading - before.heading, math.tau)
        if abs(change) <= self.motion.rotation_threshold:
            reverses = math.cos(after.direction - before.direction) < 0.0
            return self.motion.stop_time(self.motion.speed(before)) if reverses else 0.0
        angle = turn_angle(before.heading, after.heading, before.rotate_end, after.rotate_start)
        if angle is None:
            return None
        return self.motion.stop_time(self.motion.speed(before)) + self.motion.turn_time(angle)

    def _start_turn(self, heading: float, edge: MapEdge) -> float | None:
        change = math.remainder(edge.heading - heading, math.tau)
        if abs(change) <= self.motion.rotation_threshold:
            return 0.0
        return turn_angle(heading, edge.heading, RotationAtNode.BOTH, edge.rotate_start)

    def final_turn(self, edge: MapEdge, heading: float | None) -> float | None:
        if heading is None:
            return 0.0
        change = math.remainder(heading - edge.heading, math.tau)
        if abs(change) <= self.motion.rotation_threshold:
            return 0.0
        return turn_angle(edge.heading, heading, edge.rotate_end, RotationAtNode.BOTH)

    def route(
        self,
        start: str,
        heading: float,
        goal: str,
        goal_heading: float | None = None,
        avoid: Callable[[MapEdge], bool] | None = None,
        penalty: Callable[[MapEdge], float] | None = None,
    ) -> Route:
        """The quickest route from ``start`` (standing in ``heading``) to ``goal``, arriving in ``goal_heading``
        (``None``: the node's own heading from the layout, else any). ``avoid(edge)`` rules edges out;
        ``penalty(edge)`` s are added to an edge's time (to keep out of others' way where there is another).
        ``NoRoute`` says why there is none."""
        for node, what in ((start, "start"), (goal, "goal")):
            if node not in self.map.nodes:
                raise NoRoute(f"{what} node {node!r} is not on the layout for {self.map.vehicle_type}")
        wanted = goal_heading if goal_heading is not None else self.map.nodes[goal].theta
        if start == goal:
            return self._stay(start, heading, wanted)

        def weight(u: Vertex, v: Vertex, data: dict[str, Any]) -> float | None:
            if v[0] == "edge" and avoid is not None and avoid(self.map.edges[v[1]]):
                return None
            extra = penalty(self.map.edges[v[1]]) if penalty is not None and v[0] == "edge" else 0.0
            if u[0] == "at":
                if u[1] != start:
                    return None
                edge = self.map.edges[v[1]]
                turn = self._start_turn(heading, edge)
                return None if turn is None else self.motion.drive_time(edge) + self._turn_cost(turn) + extra
            if v[0] == "end":
                if v[1] != goal:
                    return None
                final = self.final_turn(self.map.edges[u[1]], wanted)
                return None if final is None else self._turn_cost(final)
            cost: float = data["cost"]
            return cost + extra

        try:
            cost, path = nx.single_source_dijkstra(self.graph, ("at", start), ("end", goal), weight=weight)
        except (nx.NetworkXNoPath, nx.NodeNotFound):
            raise NoRoute(self._why(start, goal, avoid)) from None
        edges = [self.map.edges[v[1]] for v in path if v[0] == "edge"]
        return self._assemble(start, heading, edges, wanted, float(cost))

    def _turn_cost(self, angle: float) -> float:
        return self.motion.turn_time(angle) if angle else 0.0

    def _stay(self, node: str, heading: float, wanted: float | None) -> Route:
        turn = 0.0 if wanted is None else math.remainder(wanted - heading, math.tau)
        if abs(turn) <= self.motion.rotation_threshold:
            turn = 0.0
        return Route(self.map.vehicle_type, node, heading, (), turn, self._turn_cost(turn))

    def _assemble(self, start: str, heading: float, edges: list[MapEdge], wanted: float | None, cost: float) -> Route:
        steps = []
        previous: MapEdge | None = None
        for edge in edges:
            if previous is None:
                turn = self._start_turn(heading, edge) or 0.0
                stop = True
            else:
                change = math.remainder(edge.heading - previous.heading, math.tau)
                turned = abs(change) > self.motion.rotation_threshold
                turn = (
                    (turn_angle(previous.heading, edge.heading, previous.rotate_end, edge.rotate_start) or 0.0)
                    if turned
                    else 0.0
                )
                stop = turned or math.cos(edge.direction - previous.direction) < 0.0
            steps.append(RouteStep(edge, turn, stop))
            previous = edge
        final = self.final_turn(edges[-1], wanted) or 0.0
        return Route(self.map.vehicle_type, start, heading, tuple(steps), final, cost)

    def _why(self, start: str, goal: str, avoid: Callable[[MapEdge], bool] | None) -> str:
        reachable = nx.descendants(self.graph, ("at", start))
        if ("end", goal) not in reachable:
            return f"no way from {start} to {goal} on the layout for {self.map.vehicle_type}"
        if avoid is not None:
            return f"no way from {start} to {goal} that keeps clear of the trucks in the way"
        return f"no way from {start} to {goal} that ends in the heading the layout asks for there"

    def times_from(self, start: str, heading: float, goals: Iterable[str]) -> dict[str, float]:
        """The route time from ``start`` (standing in ``heading``) to each of ``goals`` it can reach, arriving in
        each node's own heading (one search for all of them)."""
        wanted = set(goals)
        if start not in self.map.nodes or ("at", start) not in self.graph:
            return {}

        def weight(u: Vertex, v: Vertex, data: dict[str, Any]) -> float | None:
            if u[0] == "at":
                edge = self.map.edges[v[1]]
                turn = self._start_turn(heading, edge)
                return None if turn is None else self.motion.drive_time(edge) + self._turn_cost(turn)
            if v[0] == "end":
                if v[1] not in wanted:
                    return None
                final = self.final_turn(self.map.edges[u[1]], self.map.nodes[v[1]].theta)
                return None if final is None else self._turn_cost(final)
            cost: float = data["cost"]
            return cost

        times = nx.single_source_dijkstra_path_length(self.graph, ("at", start), weight=weight)
        out = {v[1]: float(c) for v, c in times.items() if v[0] == "end" and v[1] in wanted}
        if start in wanted:
            out[start] = 0.0
        return out
