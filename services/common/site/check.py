"""Everything wrong with a site before a truck moves on it, each problem with the id at fault: broken references,
duplicate ids, stations without an interaction node, nodes and edges a truck's footprint cannot use without
touching a keep-out, edges the truck cannot drive, headings it cannot reach, nodes no truck can reach or leave,
and start and parking nodes that are not on the layout. Pure: it reads a ``Site`` and the trucks' profiles.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import networkx as nx
import shapely
from shapely.geometry import Point, Polygon

from schemas.lif import unknown_fields
from schemas.vehicle import VehicleProfile
from services.common.site.layout import Site, SiteMap
from services.common.site.resources import ResourceTable
from services.common.site.routes import Motion, Router

MIN_SPEED = 0.05
"""m/s: an edge slower than this is one the truck cannot drive in any useful time."""
Severity = Literal["error", "warning"]


@dataclass(frozen=True)
class Problem:
    severity: Severity
    element: str
    """The id at fault (a node, edge, station, keep-out or truck)."""
    text: str

    def __str__(self) -> str:
        return f"{self.severity}: {self.element}: {self.text}"


def _duplicates(kind: str, ids: list[str]) -> list[Problem]:
    return [Problem("error", i, f"{kind} id used {n} times") for i, n in Counter(ids).items() if n > 1]


def check_references(site: Site) -> list[Problem]:
    layout = site.layout
    node_ids = [n.nodeId for n in layout.nodes]
    problems = _duplicates("node", node_ids) + _duplicates("edge", [e.edgeId for e in layout.edges])
    problems += _duplicates("station", [s.stationId for s in layout.stations])
    known = set(node_ids)
    for edge in layout.edges:
        for end, node in (("start", edge.startNodeId), ("end", edge.endNodeId)):
            if node not in known:
                problems.append(Problem("error", edge.edgeId, f"its {end} node {node!r} is not in the layout"))
    for station in layout.stations:
        if not station.interactionNodeIds:
            problems.append(Problem("error", station.stationId, "has no interaction node"))
        for node in station.interactionNodeIds:
            if node not in known:
                problems.append(Problem("error", station.stationId, f"interaction node {node!r} is not in the layout"))
    for field in unknown_fields(site.lif):
        problems.append(Problem("warning", field, "not a LIF 1.0 field: read and ignored"))
    return problems


def check_edges(site_map: SiteMap, site: Site) -> list[Problem]:
    problems = []
    raw = {e.edgeId: e for e in site.layout.edges}
    for edge in site_map.edges.values():
        sideways = abs(math.sin(edge.heading - edge.direction))
        if sideways > 1e-3:
            problems.append(
                Problem(
                    "error",
                    edge.id,
                    (
                        "the truck cannot drive it: it asks for a heading "
                        f"{math.degrees(edge.heading - edge.direction):.0f}° off the edge's direction, "
                        "and the truck moves only along its heading (forwards or reversing)"
                    ),
                )
            )
        if edge.max_speed is not None and edge.max_speed < MIN_SPEED:
            problems.append(Problem("error", edge.id, f"maxSpeed {edge.max_speed:g} m/s is below {MIN_SPEED} m/s"))
        props = [p for p in raw[edge.id].vehicleTypeEdgeProperties if p.vehicleTypeId == site_map.vehicle_type]
        if props and props[0].trajectory is not None:
            problems.append(Problem("error", edge.id, "has a trajectory (NURBS): forkfleet drives straight edges only"))
    for lif_edge in site.layout.edges:
        ends = (lif_edge.startNodeId, lif_edge.endNodeId)
        if lif_edge.edgeId not in site_map.edges and all(n in site_map.nodes for n in ends):
            mine = any(p.vehicleTypeId == site_map.vehicle_type for p in lif_edge.vehicleTypeEdgeProperties)
            if mine:
                problems.append(Problem("error", lif_edge.edgeId, "has no length (its two nodes are at one place)"))
    return problems


def check_keep_outs(site_map: SiteMap, table: ResourceTable, clearance: float) -> list[Problem]:
    problems = []
    areas = [(k.id, Polygon(k.polygon)) for k in site_map.keep_outs]
    for kid, area in areas:
        if not area.is_valid:
            problems.append(
                Problem("error", kid, f"its polygon is not a simple polygon ({shapely.is_valid_reason(area)})")
            )
    areas = [(k, a) for k, a in areas if a.is_valid]
    for node in site_map.nodes.values():
        for kid, area in areas:
            if area.contains(Point(node.x, node.y)):
                problems.append(Problem("error", node.id, f"lies inside keep-out {kid}"))
    docks = site_map.station_nodes | set(site_map.parking)
    for r in table.resources:
        if r.vehicle_type != site_map.vehicle_type:
            continue
        # Docking is coming close to a rack or a wall on purpose: no clearance warning there.
        near_dock = r.id in docks or (
            r.kind == "edge" and {site_map.edges[r.id].start, site_map.edges[r.id].end} & docks
        )
        for kid, area in areas:
            if r.core.intersects(area):
                what = {"edge": "driving it", "turn": "turning on the spot there", "node": "standing there"}[r.kind]
                depth = _depth(r.core, area)
                problems.append(
                    Problem("error", r.id, f"{what}, the truck's footprint enters keep-out {kid} by {depth:.2f} m")
                )
            elif clearance > 0 and not near_dock and not r.area.intersects(area) and r.area.distance(area) < clearance:
                problems.append(
                    Problem(
                        "warning",
                        r.id,
                        f"passes within {r.area.distance(area):.2f} m of keep-out {kid} (clearance {clearance:g} m)",
                    )
                )
    return _unique(problems)


def _depth(shape: Polygon, area: Polygon) -> float:
    overlap = shape.intersection(area)
    if overlap.is_empty:
        return 0.0
    minx, miny, maxx, maxy = overlap.bounds
    return float(min(maxx - minx, maxy - miny))


def _unique(problems: list[Problem]) -> list[Problem]:
    seen, out = set(), []
    for p in problems:
        if (p.element, p.text) not in seen:
            seen.add((p.element, p.text))
            out.append(p)
    return out


def check_headings(site_map: SiteMap, router: Router) -> list[Problem]:
    """A node whose own heading no truck can arrive in (no edge in has it, and no turning is allowed there)."""
    problems = []
    for node in site_map.nodes.values():
        if node.theta is None or not site_map.in_edges[node.id]:
            continue
        reachable = [e for e in site_map.in_edges[node.id] if router.final_turn(e, node.theta) is not None]
        if not reachable:
            problems.append(
                Problem(
                    "error",
                    node.id,
                    (
                        f"asks for heading {math.degrees(node.theta):.0f}° but a truck arrives otherwise "
                        "and may not turn there"
                    ),
                )
            )
    return problems


def check_reach(site_map: SiteMap, router: Router, starts: list[str]) -> list[Problem]:
    """Nodes no truck can reach from where the trucks start, and nodes a truck can reach but never leave."""
    graph = router.graph
    if not starts:  # no fleet named: the trucks could start anywhere on the layout's main connected part
        lanes = nx.DiGraph([(e.start, e.end) for e in site_map.edges.values()])
        starts = sorted(max(nx.strongly_connected_components(lanes), key=len)) if lanes else []
    if not starts:
        return []
    reached: set[str] = set()

    def ahead(node: str) -> set[str]:
        if ("at", node) not in graph:
            return set()
        return {v[1] for v in nx.descendants(graph, ("at", node)) if v[0] == "end"}

    for start in starts:
        reached |= ahead(start)
    reached |= set(starts)
    problems = [
        Problem("error", n, "no truck can reach it from where the trucks start")
        for n in site_map.nodes
        if n not in reached
    ]
    home = set(starts)
    for node in sorted(reached - home):
        if not ahead(node) & home:
            problems.append(Problem("error", node, "a truck can reach it but never get back from it (a dead end)"))
    return problems


def check_site(site: Site, profiles: Mapping[str, VehicleProfile], starts: Mapping[str, str]) -> list[Problem]:
    """Every problem of ``site`` for trucks of these profiles (vehicle type → profile), starting on ``starts``
    (truck → node; empty: the site's parking, else no reachability check)."""
    problems = check_references(site)
    for vehicle_type, profile in profiles.items():
        try:
            site_map = site.map_for(vehicle_type)
        except ValueError as error:
            problems.append(Problem("error", vehicle_type, str(error)))
            continue
        table = ResourceTable({vehicle_type: site_map}, {vehicle_type: profile}, site.traffic)
        router = Router(site_map, Motion.for_profile(profile, site.traffic.rotation_threshold))
        problems += check_edges(site_map, site) + check_keep_outs(site_map, table, site.traffic.clearance)
        problems += check_headings(site_map, router)
        for node in site.file.parking:
            if node not in site_map.nodes:
                problems.append(Problem("error", node, "is a parking node but not on the layout"))
        home = [n for n in (list(starts.values()) or list(site.file.parking)) if n in site_map.nodes]
        problems += check_reach(site_map, router, home)
    for truck, node in starts.items():
        if not any(node == n.nodeId for n in site.layout.nodes):
            problems.append(Problem("error", truck, f"start node {node!r} is not on the layout"))
    for node, n in Counter(starts.values()).items():
        if n > 1:
            problems.append(Problem("error", node, f"is the start node of {n} trucks"))
    return problems
