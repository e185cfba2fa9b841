"""A route as traffic control sees it: a sequence of steps, each with its resources.

Step 0 is where the truck stands when the route starts: the node in its heading, or the node's turning disc when
it turns there first. Each later step is a leg of an edge — an edge longer than ``PART`` is driven in legs of at
most that, so that trucks follow each other along it — and ends on a point where the truck may stop: a leg's
end on the edge (``E7~2``), or the edge's end node. A leg's resources are its part of the edge and, for an edge's
last leg, the end node in the edge's heading — or the node's turning disc when the truck turns there (to the next
edge, or at the end to the heading the layout asks for). A truck granted step k may drive to its end and no
further.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from services.common.site.layout import MapEdge, SiteMap
from services.common.site.resources import ResourceTable, bits
from services.common.site.routes import Route


@dataclass(frozen=True)
class Leg:
    edge: MapEdge
    step: int
    """Which of the route's steps (edges) it is part of (1…)."""
    part: int
    """Which part of the edge (0…)."""
    node: str
    """Where it ends: the edge's end node, or ``<edge>~<k>`` on the edge."""
    x: float
    y: float
    length: float
    turn: float
    """rad turned on the spot before it (on the edge's start node; the first leg only)."""


@dataclass(frozen=True)
class Plan:
    truck: str
    goal: str
    """Whose goal it drives (the dispatcher's goal id)."""
    revision: str
    """Changes whenever the route does (a re-route keeps the steps already granted)."""
    route: Route
    legs: tuple[Leg, ...]
    """Steps 1…n."""
    steps: tuple[int, ...]
    """Resources (bit sets) of steps 0…n."""
    remaining: tuple[int, ...]
    """``remaining[k]``: every resource of steps k…n (what the truck still needs from step k on)."""
    destination: int
    """What the truck holds standing at the end."""
    stands: tuple[int, ...]
    """Every resource in conflict with a truck stopped at each step's end (its last resource alone: the rest is
    released once the body is there); the last one is the destination's."""
    sequence: tuple[int, ...]
    """Every resource in route order: the start, then each step's."""
    ends: tuple[int, ...]
    """``ends[k]``: the position in ``sequence`` just after step k's resources."""
    step_at: tuple[int, ...]
    """The step each position of ``sequence`` belongs to."""
    start_point: tuple[float, float]
    hold: int = 0
    """A step where the truck waits while its destination is occupied (0: none): the free place it moves off to
    when it and the trucks whose places it wants each wait for another to leave first."""

    @property
    def last(self) -> int:
        return len(self.steps) - 1

    def node(self, step: int) -> str:
        """Where a truck granted ``step`` stops."""
        return self.route.start if step == 0 else self.legs[step - 1].node

    def point(self, step: int) -> tuple[float, float]:
        if step == 0:
            return self.start_point
        leg = self.legs[step - 1]
        return leg.x, leg.y

    def length_to(self, step: int) -> float:
        """m from the start to the end of ``step``."""
        return sum(leg.length for leg in self.legs[:step])

    def span(self, first: int, last: int) -> int:
        """The resources of steps ``first`` to ``last``."""
        out = 0
        for k in range(first, last + 1):
            out |= self.steps[k]
        return out

    def held(self, position: int, granted: int) -> int:
        """The resources from ``position`` in ``sequence`` to the end of step ``granted``."""
        out = 0
        for index in self.sequence[position : self.ends[granted]]:
            out |= 1 << index
        return out

    def step_of(self, position: int) -> int:
        """The step a position in ``sequence`` belongs to."""
        return self.step_at[min(position, len(self.step_at) - 1)]


def _standing(table: ResourceTable, vt: str, node: str, heading: float) -> int:
    index = table.node(vt, node, heading)
    if index is None:  # the layout's headings always include the edges': a broken table, not a broken route
        raise ValueError(f"node {node} has no resource for heading {heading:.3f}")
    return index


def _arrival(table: ResourceTable, route: Route, k: int) -> list[int]:
    """The resources of arriving on the k-th edge's end node: the node in the edge's heading — or, when the truck
    turns there, the node's turning disc and then the node in the heading it turns to (the disc is released once
    the turn is done)."""
    vt = route.vehicle_type
    edge = route.steps[k - 1].edge
    turning = route.steps[k].turn if k < len(route.steps) else route.final_turn
    turn = table.turn(vt, edge.end) if turning else None
    if turn is None:
        return [_standing(table, vt, edge.end, edge.heading)]
    after = route.steps[k].edge.heading if k < len(route.steps) else route.final_heading
    return [turn, _standing(table, vt, edge.end, after)]


def start_resources(table: ResourceTable, route: Route) -> list[int]:
    """Where the truck stands at the start: the node in its heading, or, turning there first, the node's disc and
    then the node in the heading it turns to."""
    vt = route.vehicle_type
    turns = (route.steps[0].turn if route.steps else route.final_turn) != 0.0
    heading = route.steps[0].edge.heading if route.steps else route.final_heading
    turn = table.turn(vt, route.start) if turns else None
    if turn is not None:
        return [turn, _standing(table, vt, route.start, heading)]
    node = table.node(vt, route.start, heading)
    if node is None:  # a truck standing there, its heading as measured
        node = table.node(vt, route.start, route.start_heading, table.settings.rotation_threshold)
    if node is None:
        raise ValueError(f"a truck facing {math.degrees(route.start_heading):.0f}° on {route.start} cannot drive on")
    return [node]


def make_plan(table: ResourceTable, site_map: SiteMap, truck: str, goal: str, revision: str, route: Route) -> Plan:
    vt = route.vehicle_type
    start = site_map.nodes[route.start]
    sequence = start_resources(table, route)
    ends = [len(sequence)]
    legs: list[Leg] = []
    for k, step in enumerate(route.steps, start=1):
        parts = table.edge(vt, step.edge.id)
        a, b = site_map.nodes[step.edge.start], site_map.nodes[step.edge.end]
        count = len(parts)
        points = [(a.x + (b.x - a.x) * i / count, a.y + (b.y - a.y) * i / count) for i in range(count + 1)]
        for i, ((x0, y0), (x1, y1)) in enumerate(itertools.pairwise(points)):
            final = i == count - 1
            legs.append(Leg(step.edge, k, i, step.edge.end if final else f"{step.edge.id}~{i + 1}", x1, y1,
                            math.hypot(x1 - x0, y1 - y0), step.turn if i == 0 else 0.0))  # fmt: skip
            sequence += [parts[i], *_arrival(table, route, k)] if final else [parts[i]]
            ends.append(len(sequence))
    masks = [bits(sequence[(ends[k - 1] if k else 0) : ends[k]]) for k in range(len(ends))]
    remaining = [0] * len(masks)
    acc = 0
    for k in range(len(masks) - 1, -1, -1):
        acc |= masks[k]
        remaining[k] = acc
    standing = table.node(vt, route.end, route.final_heading)
    destination = 1 << standing if standing is not None else masks[-1]
    stands = [table.conflicts[sequence[ends[k] - 1]] for k in range(len(masks))]
    stands[-1] = table.conflict_mask(destination)
    step_at = tuple(k for k in range(len(ends)) for _ in range(ends[k] - (ends[k - 1] if k else 0)))
    return Plan(truck, goal, revision, route, tuple(legs), tuple(masks), tuple(remaining), destination,
                tuple(stands), tuple(sequence), tuple(ends), step_at, (start.x, start.y))  # fmt: skip
