"""The layout's resources and which of them exclude each other, for every vehicle type on the floor.

Three kinds, each with the area a truck of that type may cover while it holds it:

- ``edge``: driving a directed edge; the footprint swept along it at the edge's heading. An edge longer than
  ``PART`` is several resources, one per part of it, so that a truck on a long edge frees it behind itself;
- ``node``: standing on (or passing) a node in one heading; the footprint there. A node has one such resource per
  heading a truck can have on it (``N7@0``, ``N7@1``);
- ``turn``: turning on the spot on a node (where the layout allows it); the disc the footprint sweeps.

Every area is grown by the traffic ``margin`` (how far a truck may stray from its nominal path). Two resources
conflict when their areas come closer than the ``clearance``: two edges that pass too close for two trucks are,
to traffic control, one resource. A resource conflicts with itself.

Conflicts are Python integers used as bit sets (bit i: resource i), so that the scheduler's checks are a few
integer ANDs whatever the fleet's size.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.strtree import STRtree

from schemas.lif import RotationAtNode
from schemas.site import TrafficSettings
from schemas.vehicle import VehicleProfile
from services.common.pivot import MAX_TURN, pivot_poses, turn_start, turning_radius
from services.common.site.geometry import footprint, grown, outline, placed, swept_straight
from services.common.site.layout import Site, SiteMap
from services.common.site.routes import turn_angle

Kind = Literal["node", "edge", "turn"]
PART = 1.5
"""m: the longest stretch of an edge that is one resource."""
SAME_HEADING = 1e-3
"""rad: headings closer than this are one (a node's heading classes)."""


@dataclass(frozen=True)
class Resource:
    index: int
    kind: Kind
    id: str
    """The node's or edge's LIF id."""
    vehicle_type: str
    heading: float | None
    """A ``node`` resource's heading (``None`` for edges and turns)."""
    core: Polygon
    """The swept footprint itself."""
    area: Polygon
    """``core`` grown by the margin: what the truck holding it may cover."""
    part: tuple[int, int] = (0, 1)
    """An edge resource's part and the edge's number of parts."""

    @property
    def label(self) -> str:
        if self.kind == "edge":
            return f"edge {self.id}" + (f" ({self.part[0] + 1}/{self.part[1]})" if self.part[1] > 1 else "")
        if self.kind == "turn":
            return f"{self.id} (turning)"
        return self.id


def bits(indices: Iterable[int]) -> int:
    mask = 0
    for i in indices:
        mask |= 1 << i
    return mask


def members(mask: int) -> list[int]:
    """The indices set in ``mask``, in order."""
    out = []
    while mask:
        low = mask & -mask
        out.append(low.bit_length() - 1)
        mask ^= low
    return out


def same_heading(a: float, b: float, tolerance: float = SAME_HEADING) -> bool:
    return abs(math.remainder(a - b, math.tau)) <= tolerance


def heading_classes(site_map: SiteMap, node: str) -> list[float]:
    """The distinct headings a truck can have standing on ``node`` (in the order first met)."""
    out: list[float] = []
    for heading in site_map.headings(node):
        if not any(same_heading(heading, known) for known in out):
            out.append(math.remainder(heading, math.tau))
    return out


def may_turn(site_map: SiteMap, node: str) -> bool:
    """Whether a truck may turn on the spot on ``node``: some edge in allows it at its end and some edge out at its
    start (LIF §8.3.9.1: the two combine as AND; a node with no edge in, or none out, lets its one side decide)."""
    ends = [e.rotate_end for e in site_map.in_edges[node]]
    starts = [e.rotate_start for e in site_map.out_edges[node]]
    end_ok = not ends or any(r is not RotationAtNode.NONE for r in ends)
    start_ok = not starts or any(r is not RotationAtNode.NONE for r in starts)
    return end_ok and start_ok


def turns_at(site_map: SiteMap, node: str, threshold: float) -> list[tuple[float, float, bool]]:
    """Every turn on the spot a truck may make on ``node``: (heading from, angle, stops short first), from an edge
    in to an edge out, from standing there to an edge out, and from an edge in to the node's own heading."""
    if not may_turn(site_map, node):
        return []
    found: list[tuple[float, float, bool]] = []

    def add(frm: float, to: float, at_end: RotationAtNode, at_start: RotationAtNode, short: bool) -> None:
        if abs(math.remainder(to - frm, math.tau)) <= threshold:
            return
        angle = turn_angle(frm, to, at_end, at_start)
        if angle is not None and abs(angle) <= MAX_TURN and (frm, angle, short) not in found:
            found.append((frm, angle, short))

    theta = site_map.nodes[node].theta
    for out in site_map.out_edges[node]:
        for inn in site_map.in_edges[node]:
            add(inn.heading, out.heading, inn.rotate_end, out.rotate_start, True)
        for heading in heading_classes(site_map, node):
            add(heading, out.heading, RotationAtNode.BOTH, out.rotate_start, False)
    if theta is not None:
        for inn in site_map.in_edges[node]:
            add(inn.heading, theta, inn.rotate_end, RotationAtNode.BOTH, True)
    return found


def turn_area(
    site_map: SiteMap, node: str, corners: NDArray[np.float64], radius: float, threshold: float
) -> Polygon | None:
    """What the footprint sweeps in every turn on the spot ``node`` allows (``pivot``'s motion, sampled every
    5°), or ``None`` where no turn happens."""
    n = site_map.nodes[node]
    parts = []
    for heading, angle, short in turns_at(site_map, node, threshold):
        x, y = turn_start(n.x, n.y, heading, angle, radius) if short else (n.x, n.y)
        samples = max(2, math.ceil(abs(angle) / math.radians(5.0)))
        feet = [placed(corners, *pose) for pose in pivot_poses(x, y, heading, angle, radius, samples)]
        for a, b in itertools.pairwise(feet):
            parts.append(shapely.convex_hull(shapely.MultiPoint(np.vstack([a, b]))))
    if not parts:
        return None
    area: Polygon = shapely.union_all(parts)
    return area


def edge_parts(site_map: SiteMap, edge: str, corners: NDArray[np.float64]) -> list[Polygon]:
    """The areas of an edge's parts, start to end: the footprint swept along each (at most ``PART`` long)."""
    e = site_map.edges[edge]
    a, b = site_map.nodes[e.start], site_map.nodes[e.end]
    count = max(1, math.ceil(e.length / PART - 1e-9))
    points = [(a.x + (b.x - a.x) * i / count, a.y + (b.y - a.y) * i / count) for i in range(count + 1)]
    return [swept_straight(corners, p, q, e.heading) for p, q in itertools.pairwise(points)]


UNIONS_KEPT = 4096
"""Unions of resource sets a table keeps for ``union``."""


class ResourceTable:
    """Every resource of every vehicle type, and their conflicts."""

    def __init__(
        self, maps: Mapping[str, SiteMap], profiles: Mapping[str, VehicleProfile], settings: TrafficSettings
    ) -> None:
        self.settings = settings
        self.maps = dict(maps)
        self.resources: list[Resource] = []
        self._edges: dict[tuple[str, str], tuple[int, ...]] = {}
        self._turns: dict[tuple[str, str], int] = {}
        self._nodes: dict[tuple[str, str], list[tuple[float, int]]] = {}
        for vehicle_type, site_map in maps.items():
            profile = profiles[vehicle_type]
            corners = outline(profile)
            radius = turning_radius(profile.geometry.wheelbase, profile.steering.delta_max)
            for node, n in site_map.nodes.items():
                for heading in heading_classes(site_map, node) or [0.0]:
                    index = self._add("node", node, vehicle_type, footprint(corners, n.x, n.y, heading), heading)
                    self._nodes.setdefault((vehicle_type, node), []).append((heading, index))
                sweep = turn_area(site_map, node, corners, radius, settings.rotation_threshold)
                if sweep is not None:
                    self._turns[(vehicle_type, node)] = self._add("turn", node, vehicle_type, sweep)
            for edge in site_map.edges:
                parts = edge_parts(site_map, edge, corners)
                self._edges[(vehicle_type, edge)] = tuple(
                    self._add("edge", edge, vehicle_type, p, part=(k, len(parts))) for k, p in enumerate(parts)
                )
        self._tree = STRtree([r.area for r in self.resources])
        self.conflicts = self._conflicts(settings.clearance)
        self._unions: dict[int, Polygon] = {}

    def union(self, mask: int) -> Polygon | None:
        """The area of ``mask``'s resources together, prepared for ``covers`` (kept: the same sets recur)."""
        found = self._unions.get(mask)
        if found is not None:
            return found
        areas = [self.resources[i].area for i in members(mask)]
        if not areas:
            return None
        union = areas[0] if len(areas) == 1 else shapely.union_all(areas)
        shapely.prepare(union)
        if len(self._unions) >= UNIONS_KEPT:
            self._unions.clear()
        self._unions[mask] = union
        return union

    def _add(
        self, kind: Kind, rid: str, vehicle_type: str, core: Polygon, heading: float | None = None,
        part: tuple[int, int] = (0, 1),
    ) -> int:  # fmt: skip
        index = len(self.resources)
        area = grown(core, self.settings.margin)
        self.resources.append(Resource(index, kind, rid, vehicle_type, heading, core, area, part))
        return index

    def _conflicts(self, clearance: float) -> list[int]:
        out = []
        for r in self.resources:
            if clearance > 0:
                near = self._tree.query(r.area, predicate="dwithin", distance=clearance)
            else:
                near = self._tree.query(r.area, predicate="intersects")
            out.append(bits(int(j) for j in near) | (1 << r.index))
        return out

    def __len__(self) -> int:
        return len(self.resources)

    # -- lookups -------------------------------------------------------------------------------------------------
    def edge(self, vehicle_type: str, edge: str) -> tuple[int, ...]:
        """The resources of an edge's parts, start to end."""
        return self._edges[(vehicle_type, edge)]

    def turn(self, vehicle_type: str, node: str) -> int | None:
        """The node's turning resource, or ``None`` where trucks do not turn."""
        return self._turns.get((vehicle_type, node))

    def node(self, vehicle_type: str, node: str, heading: float, tolerance: float = SAME_HEADING) -> int | None:
        """The resource of standing on ``node`` in ``heading`` (the nearest within ``tolerance``; ``None``: no such
        heading there)."""
        best, found = tolerance, None
        for known, index in self._nodes[(vehicle_type, node)]:
            off = abs(math.remainder(known - heading, math.tau))
            if off <= best:
                best, found = off, index
        return found

    def node_any(self, vehicle_type: str, node: str) -> list[int]:
        """Every heading resource of ``node``."""
        return [index for _, index in self._nodes[(vehicle_type, node)]]

    def conflict_mask(self, mask: int) -> int:
        """Every resource conflicting with any in ``mask``."""
        out = 0
        for i in members(mask):
            out |= self.conflicts[i]
        return out

    def covering(self, vehicle_type: str, shape: Polygon) -> int:
        """The resources of ``vehicle_type`` whose areas ``shape`` (a truck's footprint, say) touches."""
        found = self._tree.query(shape, predicate="intersects")
        return bits(int(i) for i in found if self.resources[int(i)].vehicle_type == vehicle_type)

    def near(self, shape: Polygon, distance: float) -> int:
        """The resources of every vehicle type whose areas come within ``distance`` of ``shape``."""
        if distance > 0:
            return bits(int(i) for i in self._tree.query(shape, predicate="dwithin", distance=distance))
        return self.touching(shape)

    def touching(self, shape: Polygon) -> int:
        """The resources of every vehicle type whose areas ``shape`` touches (a stray truck is everyone's
        obstacle)."""
        return bits(int(i) for i in self._tree.query(shape, predicate="intersects"))

    def labels(self, mask: int) -> list[str]:
        return [self.resources[i].label for i in members(mask)]


def standing(table: ResourceTable, vehicle_type: str, node: str) -> int:
    """Every heading resource of a node: a truck put there may stand in any of them."""
    return bits(table.node_any(vehicle_type, node))


def start_nodes(table: ResourceTable, site_map: SiteMap, trucks: list[str], given: Mapping[str, str]) -> dict[str, str]:
    """Where each truck starts: ``given`` where it says, else distinct nodes the stations do not use (parking
    first, then the layout's order) where a truck standing or turning keeps clear of every other start.
    ``ValueError`` when the floor has no room for them all."""
    vt = site_map.vehicle_type

    def footprint_of(node: str) -> int:
        turn = table.turn(vt, node)
        return standing(table, vt, node) | (1 << turn if turn is not None else 0)

    chosen = dict(given)  # a given node not on the layout is the layout check's to report
    taken = 0
    for node in chosen.values():
        if node in site_map.nodes:
            taken |= table.conflict_mask(footprint_of(node))
    candidates = [*site_map.parking, *(n for n in site_map.nodes if n not in site_map.parking)]
    for truck in trucks:
        if truck in chosen:
            continue
        for node in candidates:
            mask = footprint_of(node)
            if node in site_map.station_nodes or node in chosen.values() or mask & taken:
                continue
            chosen[truck] = node
            taken |= table.conflict_mask(mask)
            break
        else:
            raise ValueError(f"the layout has no free start node left for {truck} ({len(chosen)} trucks placed)")
    return chosen


def site_starts(site: Site, profiles: Mapping[str, VehicleProfile]) -> dict[str, str]:
    """The trucks' start nodes: the site file's, and for the rest the nodes ``forkfleet up`` chooses."""
    names = site.file.names()
    if not names:
        return dict(site.file.start_nodes)
    vehicle_type = next(iter(profiles))
    site_map = site.map_for(vehicle_type)
    table = ResourceTable({vehicle_type: site_map}, {vehicle_type: profiles[vehicle_type]}, site.traffic)
    return start_nodes(table, site_map, names, site.file.start_nodes)
